"""The ahead-of-time kernels (agv_env._backend): built, current, bit for bit the JIT kernels, and
a start-up without numba; every way they can be missing falls back to the JIT."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import agv_env  # noqa: F401
from agv_env import _backend

ROOT = Path(__file__).resolve().parents[2]
PACKAGE = Path(_backend.__file__).parent
USABLE, WHY = _backend.aot_status()


@pytest.fixture
def aot_required() -> None:
    """The ahead-of-time module must be in use: a stale or missing one fails (``make aot``, which
    make test and make test-fast run first, rebuilds it). Skipped only where it cannot be built
    (no C compiler) and CI's AGV_ENV_REQUIRE_AOT=1 is not set."""
    if USABLE:
        return
    no_compiler = shutil.which(os.environ.get("CC", "cc")) is None
    if no_compiler and "not built" in WHY and os.environ.get("AGV_ENV_REQUIRE_AOT") != "1":
        pytest.skip(f"no C compiler to build the ahead-of-time kernels: {WHY}")
    pytest.fail(f"the ahead-of-time kernels are not in use ({WHY}); run make aot")


needs_aot = pytest.mark.usefixtures("aot_required")


@pytest.fixture
def fresh_cache():  # type: ignore[no-untyped-def]
    _backend._aot.cache_clear()
    yield
    _backend._aot.cache_clear()


def test_aot_module_is_built_and_current() -> None:
    """CI sets AGV_ENV_REQUIRE_AOT=1: there the install must have built the module."""
    if not USABLE:
        if os.environ.get("AGV_ENV_REQUIRE_AOT") == "1":
            pytest.fail(f"AGV_ENV_REQUIRE_AOT=1 but the ahead-of-time kernels are not used: {WHY}")
        pytest.skip(WHY)
    env = gym.make("agv_env/SineHeading-v0")
    assert env.unwrapped.core.kernels.origin == "aot"
    small = gym.make_vec("agv_env/SineHeading-v0", num_envs=_backend.SERIAL_MAX_ENVS)
    assert small.unwrapped.core.kernels.origin == "aot"  # a few sub-envs: the single env's serial kernels
    vec = gym.make_vec("agv_env/SineHeading-v0", num_envs=_backend.SERIAL_MAX_ENVS + 1)
    assert vec.unwrapped.core.kernels.origin == "jit"  # the parallel kernel


def _vector_core(mode: str, n: int = 24):  # type: ignore[no-untyped-def]
    mix = ["random_road", "double_lane_change", "circle", "figure_eight", "constant_heading"]
    envs = gym.make_vec("agv_env/SineHeading-v0", num_envs=n, action_mode=mode, scenario=mix, randomize=True)
    envs.reset(seed=3)
    return envs.unwrapped.core


@needs_aot
@pytest.mark.parametrize("mode", ["voltage", "setpoint", "ideal"])
def test_aot_and_jit_kernels_agree_bit_for_bit(mode: str) -> None:
    """Step, initial state and road builder, on 24 vehicles over a scenario mix, random
    vehicles and actions to the limits (saturated +-1 included), for 400 steps."""
    from agv_env import _aot
    from agv_env import _kernels as K

    core = _vector_core(mode)
    rng = np.random.default_rng(0)
    arrays = ("S", "obs", "out", "flags")
    twins = {name: getattr(core, name).copy() for name in arrays}
    for t in range(400):
        a = np.clip(rng.normal(0, 0.8, (core.num_envs, 2)) * (1 + (t % 50 < 10)), -1.5, 1.5)
        skip = rng.random(core.num_envs) < 0.1
        r_aot = _aot.step(core.S, core.P, core.bank, core.meta, core.kernel_config, a, skip, core.obs, core.out,
                          core.flags)
        r_jit = K.step_serial(twins["S"], core.P, core.bank, core.meta, core.kernel_config, a, skip, twins["obs"],
                              twins["out"], twins["flags"])
        assert r_aot == r_jit == -1
        for name in arrays:
            np.testing.assert_array_equal(getattr(core, name), twins[name], err_msg=f"{name} at step {t}")
        if t % 100 == 99:  # restart every vehicle with the same draws on both sides
            rows = np.arange(core.num_envs)
            unit = rng.random((core.num_envs, 3))
            fixed = np.full(3, np.nan)
            _aot.init(core.S, core.P, core.bank, core.meta, core.kernel_config, rows, unit, core.initial_noise, fixed,
                      core.obs, core.out, core.flags)
            K.init_rows(twins["S"], core.P, core.bank, core.meta, core.kernel_config, rows, unit, core.initial_noise,
                        fixed, twins["obs"], twins["out"], twins["flags"])
    assert np.abs(core.S).max() > 1.0
    bad = np.array([[0.0, 0.0]] * (core.num_envs - 1) + [[np.nan, 0.0]])
    assert _aot.step(core.S, core.P, core.bank, core.meta, core.kernel_config, bad, core.no_skip, core.obs, core.out,
                     core.flags) == core.num_envs - 1


@needs_aot
def test_aot_road_builder_equals_jit() -> None:
    from agv_env import _aot
    from agv_env import _kernels as K

    core = _vector_core("voltage", n=2)
    rng = np.random.default_rng(1)
    rows = core.road_rows
    for _ in range(50):
        u = rng.random(K.R.N_DRAWS)
        a, b = np.zeros((rows, core.bank.shape[1])), np.zeros((rows, core.bank.shape[1]))
        assert _aot.build_road(u, core.road_args, core.duration, a) == K.build_road(u, core.road_args,
                                                                                      core.duration, b)
        np.testing.assert_array_equal(a, b)


def _batched_roads(build_roads, core, u, slots):  # type: ignore[no-untyped-def]
    bank = np.zeros_like(core.bank)
    build_roads(u, core.road_args, core.duration, bank, (core._road_base + slots * core.road_rows).astype(np.int64),
                core.road_rows)
    return bank


def test_batched_road_builders_equal_one_road_at_a_time() -> None:
    """An autoreset builds its new roads in one call (in parallel in a vector env): each road is
    the one build_road makes from the same draws, in its own slot, and the other slots are
    untouched."""
    from agv_env import _kernels as K

    core = _vector_core("voltage", n=12)
    rng = np.random.default_rng(3)
    slots = np.array([7, 0, 11, 3, 4])  # not in order, and not every slot
    u = rng.random((len(slots), K.R.N_DRAWS))
    expected = np.zeros_like(core.bank)
    for k, slot in enumerate(slots):
        off = core._road_base + slot * core.road_rows
        K.build_road(u[k], core.road_args, core.duration, expected[off:off + core.road_rows])
    assert np.abs(expected).max() > 1.0
    for build_roads in (K.build_roads_serial, K.build_roads_parallel):
        np.testing.assert_array_equal(_batched_roads(build_roads, core, u, slots), expected)
    if USABLE:
        from agv_env import _aot

        np.testing.assert_array_equal(_batched_roads(_aot.build_roads, core, u, slots), expected)


def test_warming_the_tables_changes_nothing() -> None:
    """The step loads each block's table rows before its physics where vehicles have tables of
    their own (C_WARM): a speed-up only, so the same steps without it give the same bits."""
    from agv_env import layout as L

    assert gym.make_vec("agv_env/SineHeading-v0", num_envs=12).unwrapped.core.kernel_config[L.C_WARM] == 0.0
    envs = [gym.make_vec("agv_env/RandomRoad-v0", num_envs=12) for _ in range(2)]
    assert envs[0].unwrapped.core.kernel_config[L.C_WARM] == 1.0
    envs[1].unwrapped.core.kernel_config[L.C_WARM] = 0.0
    actions = np.random.default_rng(2).uniform(-1, 1, (120, 12, 2))
    for e in envs:
        e.reset(seed=4)
    for a in actions:
        got = [e.step(a) for e in envs]
        for x, y in zip(got[0][:4], got[1][:4]):
            np.testing.assert_array_equal(x, y)
    np.testing.assert_array_equal(envs[0].unwrapped.core.S, envs[1].unwrapped.core.S)


@needs_aot
@pytest.mark.parametrize("env_id", ["agv_env/SineHeading-v0", "agv_env/RandomRoad-v0"])
def test_single_env_same_episodes_with_either_kernels(env_id: str, monkeypatch: pytest.MonkeyPatch) -> None:
    actions = np.random.default_rng(5).uniform(-1, 1, (600, 2))
    runs = {}
    for choice in ("aot", "jit"):
        monkeypatch.setenv(_backend.ENV_VAR, choice)
        env = gym.make(env_id, horizon=3.0)
        assert env.unwrapped.core.kernels.origin == choice
        obs, _ = env.reset(seed=11)
        trace = [obs]
        for a in actions:
            obs, r, term, trunc, info = env.step(a)
            trace.append(np.append(obs, [r, term, trunc, info["lateral_error"]]))
            if term or trunc:
                obs, _ = env.reset()
                trace.append(obs)
        runs[choice] = np.concatenate(trace)
    np.testing.assert_array_equal(runs["aot"], runs["jit"])


@needs_aot
def test_fresh_process_single_env_never_imports_numba() -> None:
    code = textwrap.dedent("""
        import sys
        import gymnasium as gym
        import agv_env
        for env_id in ("agv_env/SineHeading-v0", "agv_env/RandomRoad-v0"):
            env = gym.make(env_id)
            env.reset(seed=0)
            for _ in range(3):
                env.step(env.action_space.sample())
        small = gym.make_vec("agv_env/SineHeading-v0", num_envs={n})  # a few sub-envs: the serial kernels
        small.reset(seed=0)
        small.step(small.action_space.sample())
        assert "numba" not in sys.modules, "numba was imported"
        vec = gym.make_vec("agv_env/SineHeading-v0", num_envs={n} + 1)  # the parallel JIT kernel
        vec.reset(seed=0)
        vec.step(vec.action_space.sample())
        assert "numba" in sys.modules
        print("ok")
    """).replace("{n}", str(_backend.SERIAL_MAX_ENVS))
    env = {k: v for k, v in os.environ.items() if k != _backend.ENV_VAR}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr


def test_stale_module_falls_back_to_jit(monkeypatch: pytest.MonkeyPatch, fresh_cache: None) -> None:
    monkeypatch.delenv(_backend.ENV_VAR, raising=False)
    monkeypatch.setattr(_backend, "source_stamp", lambda folder=None: -1)  # no module has this stamp
    use, why = _backend.aot_status()
    assert not use and ("stale" in why or "not built" in why)
    assert _backend.kernels(parallel=False).origin == "jit"
    assert gym.make("agv_env/SineHeading-v0").unwrapped.core.kernels.origin == "jit"
    monkeypatch.setenv(_backend.ENV_VAR, "aot")
    with pytest.raises(RuntimeError, match="AGV_ENV_KERNELS=aot"):
        gym.make("agv_env/SineHeading-v0")


def test_missing_module_falls_back_to_jit(monkeypatch: pytest.MonkeyPatch, fresh_cache: None) -> None:
    monkeypatch.delenv(_backend.ENV_VAR, raising=False)
    monkeypatch.setattr(_backend, "AOT_MODULE", "_aot_not_there")
    use, why = _backend.aot_status()
    assert not use and "not built" in why and "make aot" in why
    env = gym.make("agv_env/SineHeading-v0")
    assert env.unwrapped.core.kernels.origin == "jit"
    env.reset(seed=0)
    assert np.isfinite(env.step(np.array([1.0, 1.0]))[0]).all()


def test_a_module_without_a_stamp_is_not_taken(monkeypatch: pytest.MonkeyPatch, fresh_cache: None) -> None:
    monkeypatch.delenv(_backend.ENV_VAR, raising=False)
    monkeypatch.setattr(_backend, "AOT_MODULE", "layout")  # importable, but not a kernels module
    use, why = _backend.aot_status()
    assert not use and "AttributeError" in why
    assert _backend.kernels(parallel=False).origin == "jit"


def test_numba_disable_jit_runs_the_plain_python_kernels(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(_backend.ENV_VAR, raising=False)
    monkeypatch.setenv("NUMBA_DISABLE_JIT", "1")
    use, why = _backend.aot_status()
    assert not use and "NUMBA_DISABLE_JIT" in why
    monkeypatch.setenv(_backend.ENV_VAR, "jit")
    assert _backend.aot_status() == (False, "AGV_ENV_KERNELS=jit")
    # and a fresh process under NUMBA_DISABLE_JIT=1 steps a single env with them: plain Python
    # functions (no numba dispatcher), giving the compiled kernels' trajectory
    code = textwrap.dedent("""
        import inspect, json, sys
        import gymnasium as gym, numpy as np
        import agv_env
        env = gym.make("agv_env/SineHeading-v0")
        env.reset(seed=3)
        step = env.unwrapped.core.kernels.step
        obs = [env.step(np.array([0.4, -0.2], np.float32))[0].tolist() for _ in range(30)]
        print(json.dumps({"python": inspect.isfunction(step), "kind": agv_env.kernel_status()["single_env"],
                          "obs": obs}))
    """)
    env = {k: v for k, v in os.environ.items() if k != _backend.ENV_VAR}
    plain = json.loads(subprocess.run([sys.executable, "-c", code], env={**env, "NUMBA_DISABLE_JIT": "1"},
                                      capture_output=True, text=True, check=True, cwd=ROOT).stdout)
    compiled = json.loads(subprocess.run([sys.executable, "-c", code], env={**env, "NUMBA_DISABLE_JIT": "0"},
                                         capture_output=True, text=True, check=True, cwd=ROOT).stdout)
    assert plain["python"] and plain["kind"] == "python" and not compiled["python"]
    np.testing.assert_allclose(plain["obs"], compiled["obs"], rtol=1e-6, atol=1e-9)


def test_bad_choice_names_the_valid_ones(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(_backend.ENV_VAR, "fast")
    with pytest.raises(ValueError, match="'fast' is not valid; choose one of auto, aot, jit"):
        gym.make("agv_env/SineHeading-v0")


def test_kernel_sources_list_is_complete() -> None:
    """The stamp covers every module the kernels are compiled from: import agv_env._kernels under
    a bare package (as setup.py does) and list what came with it."""
    code = textwrap.dedent(f"""
        import sys, types
        package = types.ModuleType("agv_env")
        package.__path__ = [{str(PACKAGE)!r}]
        sys.modules["agv_env"] = package
        import agv_env._kernels
        print(" ".join(sorted(m.__file__.rsplit("/", 1)[1] for n, m in sys.modules.items()
                              if n.startswith("agv_env."))))
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=300)
    assert out.stdout.split() == sorted(_backend.KERNEL_SOURCES)


def test_stamp_changes_with_any_kernel_source(tmp_path: Path) -> None:
    for name in _backend.KERNEL_SOURCES:
        shutil.copy(PACKAGE / name, tmp_path / name)
    base = _backend.source_stamp(tmp_path)
    assert base == _backend.source_stamp() and 0 <= base < 2**60
    for name in _backend.KERNEL_SOURCES:
        original = (tmp_path / name).read_bytes()
        (tmp_path / name).write_bytes(original + b"\n")
        assert _backend.source_stamp(tmp_path) != base, name
        (tmp_path / name).write_bytes(original)


def test_install_without_a_compiler_goes_on_jit_only(tmp_path: Path) -> None:
    """setup.py's build with a C compiler that fails: a warning, exit 0, and no module."""
    env = dict(os.environ, CC="/bin/false")
    out = subprocess.run([sys.executable, "setup.py", "-q", "build_ext", "--build-lib", str(tmp_path / "lib"),
                          "--build-temp", str(tmp_path / "tmp")], cwd=ROOT, capture_output=True, text=True,
                         env=env, timeout=600)
    assert out.returncode == 0, out.stderr
    assert "the ahead-of-time kernels were not built" in out.stderr + out.stdout
    assert not list(tmp_path.rglob("*.so"))


def test_a_changed_kernel_source_drops_the_jit_cache(tmp_path: Path) -> None:
    """numba keys a cached kernel on its own file only; a constant of agv_env.layout it reads would
    otherwise stay compiled in (found by editing the reward's lateral scale: the JIT kept the old one)."""
    from agv_env.jitcache import clear_stale

    pkg = tmp_path / "pkg"
    (pkg / "__pycache__").mkdir(parents=True)
    layout, kernels = pkg / "layout.py", pkg / "_kernels.py"
    layout.write_text("SCALE = 2.0\n")
    kernels.write_text("from pkg.layout import SCALE\n")
    cache = pkg / "__pycache__"
    cached = [cache / "_kernels.step-10.py311.nbi", cache / "_kernels.step-10.py311.1.nbc"]
    for path in cached:
        path.write_text("machine code")
    assert clear_stale(pkg, [kernels, layout])  # no stamp yet: whatever is cached may be stale
    for path in cached:
        path.write_text("machine code")
    assert not clear_stale(pkg, [kernels, layout]) and all(p.exists() for p in cached)  # unchanged: kept
    layout.write_text("SCALE = 3.0\n")  # the kernel's own file is untouched
    assert clear_stale(pkg, [kernels, layout]) and not any(p.exists() for p in cached)
    assert not clear_stale(pkg, [kernels, layout])
