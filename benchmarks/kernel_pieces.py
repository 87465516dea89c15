"""Where a vector env-step's time goes: each piece of the kernel timed alone on one core.

Imported by ``bench_env.py`` (its ``pieces`` table). Every piece runs the kernel's own compiled
functions (agv_env._kernels) over 4096 vehicles of SineHeading-v0 in states reached under random
actions, in ns per env-step per core (one numba thread; one env-step = two physics steps):

- body: the vectorized RK4 of the bicycle (:func:`agv_env._kernels.body_block`, with the gather of
  the vehicles' constants and states into its scratch);
- motors, limit idle: both motors from states and voltages that keep the current inside the
  limit (:func:`agv_env._kernels.motors_block`, with the gather of the constants, states and
  voltages: the zero-order hold and the test that it stayed inside);
- motors at the limit: both motors switched limit to limit every step (full voltage, sign
  flipped): current-driven phases, their ends, the crossings of the limit;
- observation and reward: projection on the reference, observation, info, reward terms, flags;
- Python side: ``envs.step`` minus the kernel call, autoreset included;
- the floor: the same body at its vectorized cost, plus the motors' zero-order hold alone
  vectorized across vehicles (what the motors cost if no current limit existed).
"""

from __future__ import annotations

import gc
import time
from typing import Any

import gymnasium as gym
import numpy as np

ENV_ID = "agv_env/SineHeading-v0"


def _jit_pieces() -> dict[str, Any]:
    from numba import njit

    from agv_env import _kernels as K
    from agv_env import layout as L
    from agv_env.actuators import action_to_inputs

    @njit(error_model="numpy")
    def body(S, P, dt, reps):  # type: ignore[no-untyped-def]
        src = np.zeros(K.BODY_ROWS * K.BLOCK)
        dst = np.zeros_like(src)
        for _ in range(reps):
            for lo in range(0, S.shape[0] - K.BLOCK + 1, K.BLOCK):
                for j in range(K.BLOCK):
                    i = lo + j
                    K.put_body_constants(P, i, src, j)
                    src[K.B_X * K.BLOCK + j], src[K.B_Y * K.BLOCK + j] = S[i, L.S_X], S[i, L.S_Y]
                    src[K.B_PSI * K.BLOCK + j], src[K.B_VY * K.BLOCK + j] = S[i, L.S_PSI], S[i, L.S_VY]
                    src[K.B_R * K.BLOCK + j] = S[i, L.S_R]
                    src[K.B_D0 * K.BLOCK + j] = src[K.B_D1 * K.BLOCK + j] = S[i, L.S_DELTA]
                    src[K.B_V0 * K.BLOCK + j] = src[K.B_V1 * K.BLOCK + j] = S[i, L.S_VX]
                for _ in range(2):
                    K.body_block(0, src, dst, K.BLOCK, dt)

    @njit(error_model="numpy")
    def motors(S, P, A, dt, reps, flip):  # type: ignore[no-untyped-def]
        x = np.zeros(K.MOTOR_ROWS * K.BLOCK)
        y = np.zeros(K.MOTOR_OUT_ROWS * K.BLOCK)
        skip = np.zeros(S.shape[0], dtype=np.bool_)
        sign = 1.0
        for _ in range(reps):
            for lo in range(0, S.shape[0] - K.BLOCK + 1, K.BLOCK):
                K.put_motor_constants(P, lo, K.BLOCK, x)
                for i in range(lo, lo + K.BLOCK):
                    S[i, L.S_US], S[i, L.S_UD] = action_to_inputs(L.MODE_VOLTAGE, P, i, sign * A[i, 0], sign * A[i, 1],
                                                                  S[i, L.S_DELTA], S[i, L.S_DRATE], S[i, L.S_VX])
                for _ in range(2):
                    K.motors_block(P, S, skip, lo, K.BLOCK, x, y, dt)
            if flip:
                sign = -sign

    @njit(error_model="numpy")
    def zoh(S, P, A, reps):  # type: ignore[no-untyped-def]
        for _ in range(reps):
            for i in range(S.shape[0]):  # no branch, no call: the compiler vectorizes it
                us, ud = A[i, 0] * P[i, L.P_SV], A[i, 1] * P[i, L.P_DV]
                for _ in range(2):
                    a, b = L.P_SAD, L.P_SBD
                    c, w, th = S[i, L.S_SI], S[i, L.S_SW], S[i, L.S_STH]
                    S[i, L.S_SI] = P[i, a] * c + P[i, a + 1] * w + P[i, a + 2] * th + P[i, b] * us
                    S[i, L.S_SW] = P[i, a + 3] * c + P[i, a + 4] * w + P[i, a + 5] * th + P[i, b + 1] * us
                    S[i, L.S_STH] = P[i, a + 6] * c + P[i, a + 7] * w + P[i, a + 8] * th + P[i, b + 2] * us
                    a, b = L.P_DAD, L.P_DBD
                    c, w = S[i, L.S_DI], S[i, L.S_DW]
                    S[i, L.S_DI] = P[i, a] * c + P[i, a + 1] * w + P[i, b] * ud
                    S[i, L.S_DW] = P[i, a + 2] * c + P[i, a + 3] * w + P[i, b + 1] * ud

    @njit(error_model="numpy")
    def observe(S, bank, meta, cfg, A, obs, out, flags, reps):  # type: ignore[no-untyped-def]
        for _ in range(reps):
            for i in range(S.shape[0]):
                K.finish_one(i, S, bank, meta, cfg, A, obs, out, flags)

    return {"body": body, "motors": motors, "zoh": zoh, "observe": observe}


def _best(f: Any, reps: int, repeats: int, n: int) -> float:
    """Best of ``repeats`` calls of ``f(reps)``, in ns per vehicle per repetition."""
    f(1)  # compile / warm
    best = min(_timed(f, reps) for _ in range(repeats))
    return 1e9 * best / reps / n


def _timed(f: Any, reps: int) -> float:
    t0 = time.perf_counter()
    f(reps)
    return time.perf_counter() - t0


def kernel_pieces(num_envs: int = 4096, repeats: int = 5, reps: int = 20) -> dict[str, float]:
    """Each piece's cost [ns per env-step on one core] (see the module doc)."""
    import numba

    from agv_env import layout as L

    threads = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        envs = gym.make_vec(ENV_ID, num_envs=num_envs)
        envs.reset(seed=0)
        envs.action_space.seed(0)
        actions = [envs.action_space.sample() for _ in range(8)]
        for k in range(50):  # a mix of states under random actions
            envs.step(actions[k % 8])
        core = envs.unwrapped.core
        n = core.num_envs
        dt = float(core.kernel_config[L.C_DTSIM])
        f = _jit_pieces()
        s_random = core.S.copy()
        # a drive voltage at the back-EMF and a small steering one keep both currents inside
        small = np.full((n, 2), 0.01)
        small[:, 1] = core.P[:, L.P_DKB] * core.S[:, L.S_DW] / core.P[:, L.P_DV]
        idle = core.S.copy()
        f["motors"](idle, core.P, small, dt, 300, False)  # settle inside the limit
        inside = float(np.mean((np.abs(idle[:, L.S_DI]) < core.P[:, L.P_DI] * (1 - 1e-12))
                               & (np.abs(idle[:, L.S_SI]) < core.P[:, L.P_SI] * (1 - 1e-12))))
        full = np.ones((n, 2))
        obs, out, flags = core.obs.copy(), core.out.copy(), core.flags.copy()
        a64 = np.asarray(actions[0], dtype=np.float64)
        res = {
            "body": _best(lambda r: f["body"](s_random.copy(), core.P, dt, r), reps, repeats, n),
            "motors_idle": _best(lambda r: f["motors"](idle.copy(), core.P, small, dt, r, False), reps, repeats, n),
            "motors_at_limit": _best(lambda r: f["motors"](s_random.copy(), core.P, full, dt, r, True), reps, repeats,
                                     n),
            "motors_zoh_only": _best(lambda r: f["zoh"](s_random.copy(), core.P, small, r), reps, repeats, n),
            "observation_and_reward": _best(lambda r: f["observe"](s_random.copy(), core.bank, core.meta,
                                                                    core.kernel_config, a64, obs, out, flags, r),
                                            reps, repeats, n),
            "idle_fraction": inside,
        }
        # the whole step, and the kernel call inside it (the rest: the Python around it, autoreset included)
        kernel_time = [0.0]
        step = core.step

        def timed_step(*args: Any, **kwargs: Any) -> None:
            t0 = time.perf_counter()
            step(*args, **kwargs)
            kernel_time[0] += time.perf_counter() - t0

        core.step = timed_step  # type: ignore[method-assign]
        runs = []
        gc.collect()  # the garbage of the compilations above would be collected inside the timing
        for _ in range(repeats):
            kernel_time[0] = 0.0
            runs.append((_timed(lambda r: [envs.step(actions[k % 8]) for k in range(r)], 5 * reps), kernel_time[0]))
        total, inner = min(runs)
        res["step_total"] = 1e9 * total / (5 * reps) / n
        res["kernel_step"] = 1e9 * inner / (5 * reps) / n
        res["python_side"] = res["step_total"] - res["kernel_step"]
        res["floor"] = res["body"] + res["motors_zoh_only"]
        envs.close()
    finally:
        numba.set_num_threads(threads)
    return res


def render_pieces(p: dict[str, float]) -> str:
    rows = [("body (RK4, vectorized)", "body"), ("motors, current limit idle", "motors_idle"),
            ("motors, switched limit to limit every step", "motors_at_limit"),
            ("projection, observation, reward", "observation_and_reward"),
            ("Python side of envs.step (autoreset included)", "python_side"),
            ("whole envs.step", "step_total"), ("of which the kernel call", "kernel_step"),
            ("floor: the body + the motors' zero-order hold alone, vectorized", "floor")]
    lines = ["| piece (4096 envs, one core) | ns per env-step |", "|---|---|"]
    lines += [f"| {label} | {p[key]:.0f} |" for label, key in rows]
    lines.append(f"\n(motors idle: {100 * p['idle_fraction']:.0f} % of the vehicles inside both limits)")
    return "\n".join(lines)


if __name__ == "__main__":
    print(render_pieces(kernel_pieces()))
