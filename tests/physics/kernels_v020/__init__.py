"""The plant kernels of agv-env 0.2.0 (``agv_env/_kernels.py`` and ``agv_env/actuators.py`` as
they were before the kernel was restructured for speed), kept verbatim as the reference that
``tests/physics/test_kernel_reference.py`` holds the current kernels to. Only their import of
the actuators is made relative (and sorted below the absolute ones); nothing else may change
here."""
