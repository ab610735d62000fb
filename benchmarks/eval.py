"""Evaluator throughput: env steps/s per worker, 1 -> 2 worker speed-up, Ray against the process pool,
batched against one-by-one policy calls (tiny OE-VLA model), and what a full OE-CALVIN evaluation costs on N cores.

    .venv/bin/python benchmarks/eval.py [--work-ms 20] [--sequences 8] [--skip-ray] [--skip-model] [--json OUT]

The stand-in env (oe_bench.evaluate.standin) burns `--work-ms` of CPU per rendered observation, so those figures
isolate the evaluator's own overhead and its scaling. Where calvin_env and ../shared/calvin_sim_mini are present
(`--real`, default when both are), the real simulator is measured too: a step with and without the cameras, and the
calvin_sim_mini validation replay end to end, rendering only when looked at against --render-every-step (same driver
process, fresh env workers each). The full-run table uses the real step costs when measured, else EVAL_RECIPE's 82.1 ms.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.timing import write_report  # noqa: E402
from oe_bench.evaluate.estimate import Estimate, duration  # noqa: E402
from oe_bench.evaluate.rollout import RolloutConfig, SequenceSpec, SubtaskSpec  # noqa: E402
from oe_bench.evaluate.runner import RunOptions, run_evaluation  # noqa: E402
from oe_bench.evaluate.standin import ForwardPolicyFactory, StandInEnv, StandInEnvSpec  # noqa: E402

REAL_STEP_S = 0.0821  # EVAL_RECIPE §2: one calvin_env step with both cameras, CPU TinyRenderer
REAL_RESET_S = 0.0774
FULL_SEQUENCES = 1500  # 300 sequences x 5 subsets


def sequences(n: int) -> list[SequenceSpec]:
    # Every chain runs all five subtasks of 40 steps (need = 40 forward steps): 200 steps per sequence.
    return [SequenceSpec(i, "lang", np.zeros(15), np.zeros(24), tuple(SubtaskSpec(t, ("x",)) for t in "abcde"))
            for i in range(n)]


def env_step_ms(work_ms: float, steps: int = 200) -> float:
    env = StandInEnv(work_ms)
    env.reset(np.zeros(15), np.zeros(24))
    action = np.array([1.0, 0, 0, 0, 0, 0, 1])
    t = time.perf_counter()
    for _ in range(steps):
        env.step(action)
        env.get_info()
    return 1000 * (time.perf_counter() - t) / steps


def rollout_step_ms(repeats: int = 20) -> float:
    """The evaluator's own cost per step: run_sequence on the free stand-in (chunk handling, checks, oracle)."""
    from oe_bench.evaluate.rollout import run_sequence
    from oe_bench.evaluate.standin import ForwardPolicy

    env, oracle = StandInEnvSpec(need={t: 40 for t in "abcde"})()
    seq = sequences(1)[0]
    t = time.perf_counter()
    steps = sum(run_sequence(env, oracle, ForwardPolicy(), seq, RolloutConfig(max_steps=60)).env_steps
                for _ in range(repeats))
    return 1000 * (time.perf_counter() - t) / steps


def evaluation(n: int, work_ms: float, options: RunOptions) -> dict:
    """Wall time of a whole run and the steady rate (steps / time spent rolling out, executor start excluded)."""
    with tempfile.TemporaryDirectory() as out:
        events = []
        t0 = time.perf_counter()
        run_evaluation(sequences(n), ["lang"], StandInEnvSpec(need={t: 40 for t in "abcde"}, work_ms=work_ms),
                       ForwardPolicyFactory(), out, RolloutConfig(max_steps=60), options,
                       progress=lambda e, d: events.append((e, time.perf_counter())))
        wall = time.perf_counter() - t0
        timing = json.loads((Path(out) / "timing.json").read_text())
    stamps = [t for e, t in events if e == "sequence"]
    first = next(t for e, t in events if e == "estimate")  # executor up, env built, calibrated
    steps = timing["env_steps"]
    return {"wall_s": wall, "steps": steps, "startup_s": first - t0, "steady_steps_per_s": steps / (stamps[-1] - first)}


def policy_calls(batch_sizes=(1, 2, 4, 8), repeats: int = 3) -> dict:
    """Calls/s of the tiny OE-VLA model: one by one against act_batch, and through the server with 8 clients."""
    from oe_bench.evaluate.oevla import OEVLAAdapter
    from oe_bench.evaluate.protocol import HTTPPolicy, PolicyServer
    from oe_train import model as models
    from oe_train.action_tokenizer import ActionTokenizer
    from oe_train.data import SampleOptions
    from oe_train.policy import OEVLAPolicy

    loaded = models.load("tiny", seed=0)
    policy = OEVLAPolicy(loaded, ActionTokenizer.unit(models.action_token_ids(loaded)), SampleOptions(), "plain", "cpu")
    adapter = OEVLAAdapter(policy)
    rng = np.random.default_rng(0)
    obs = {"rgb_static": rng.integers(0, 255, (200, 200, 3), dtype=np.uint8),
           "rgb_gripper": rng.integers(0, 255, (84, 84, 3), dtype=np.uint8)}
    instruction = ["grasp the ", rng.integers(0, 255, (60, 60, 3), dtype=np.uint8), " and lift it"]
    adapter.act(obs, instruction)  # warm-up
    out = {}
    for b in batch_sizes:
        times = []
        for _ in range(repeats):
            t = time.perf_counter()
            adapter.act_batch([obs] * b, [instruction] * b) if b > 1 else adapter.act(obs, instruction)
            times.append(time.perf_counter() - t)
        out[f"batch_{b}_calls_per_s"] = b / statistics.median(times)

    def served(batched: bool, clients: int = 8, calls: int = 3) -> float:
        target = adapter if batched else _Unbatched(adapter)
        with PolicyServer(target, max_batch=clients, max_wait_ms=20) as server:
            def client():
                c = HTTPPolicy(server.url)
                for _ in range(calls):
                    c.act(obs, instruction)
                c.close()

            threads = [threading.Thread(target=client) for _ in range(clients)]
            t = time.perf_counter()
            for th in threads:
                th.start()
            for th in threads:
                th.join()
            rate = clients * calls / (time.perf_counter() - t)
            out[f"server_{'batched' if batched else 'serial'}_batch_sizes"] = dict(sorted(server.batch_sizes.items()))
        return rate

    out["server_serial_calls_per_s"] = served(False)
    out["server_batched_calls_per_s"] = served(True)
    return out


class _Unbatched:
    action_space = "rel"

    def __init__(self, inner):
        self.inner = inner

    def reset(self):
        pass

    def act(self, observation, instruction):
        return self.inner.act(observation, instruction)


SIM_MINI = ROOT.parent / "shared" / "calvin_sim_mini" / "validation"


def _real_costs(steps: int = 30) -> dict:
    """In a fresh process (one env per process): median seconds of a step with / without the cameras, a render."""
    from oe_bench.evaluate.calvin import CalvinEnvSpec
    from oe_bench.evaluate.inputs import load_inputs

    seq = load_inputs(SIM_MINI).sequences[0]
    env, _ = CalvinEnvSpec(str(SIM_MINI), "cpu")("abs")
    demo = seq.subtasks[0].demo
    out = {}
    for name, fn in (("reset_s", lambda k: env.reset(seq.robot_obs, seq.scene_obs)),
                     ("step_render_s", lambda k: env.step(demo[k % len(demo)], True)),
                     ("step_s", lambda k: env.step(demo[k % len(demo)], False)),
                     ("render_s", lambda k: env.get_obs())):
        times = []
        for k in range(steps if name != "reset_s" else 5):
            t = time.perf_counter()
            fn(k)
            times.append(time.perf_counter() - t)
        out[name] = statistics.median(times)
    env.close()
    return out


def real_env() -> dict:
    """The real simulator: step costs, and the sim_mini replay end to end with both rendering modes."""
    from concurrent.futures import ProcessPoolExecutor
    import multiprocessing as mp

    from oe_bench.evaluate.runner import EvalConfig, evaluate as run_eval

    with ProcessPoolExecutor(1, mp_context=mp.get_context("spawn")) as pool:
        res = pool.submit(_real_costs).result()
    res["step_speedup"] = res["step_render_s"] / res["step_s"]
    for every in (True, False):
        with tempfile.TemporaryDirectory() as out:
            t = time.perf_counter()
            report = run_eval(EvalConfig(str(SIM_MINI), "replay", out, render="cpu", render_every_step=every,
                                         run=RunOptions(workers=2)))
            key = "replay_every_step" if every else "replay_on_demand"
            res[key] = {"wall_s": time.perf_counter() - t, "solved": sum(s["completed"] for s in report["sequences"]),
                        "steps": [s["subtasks"][0]["steps"] for s in report["sequences"]]}
    res["replay_same_outcome"] = res["replay_every_step"]["steps"] == res["replay_on_demand"]["steps"]
    res["replay_speedup_end_to_end"] = res["replay_every_step"]["wall_s"] / res["replay_on_demand"]["wall_s"]
    return res


def full_run_table(overhead_ms: float, act_ms: float, cores=(1, 2, 16, 32, 64), step_s: float = REAL_STEP_S,
                   reset_s: float = REAL_RESET_S) -> list[dict]:
    """A 1500-sequence evaluation with the real simulator's step cost plus the measured evaluator overhead; a policy
    call every 5 steps costs `act_ms` (its rendering included)."""
    rows = []
    for n in cores:
        est = Estimate(FULL_SEQUENCES, n, step_s + overhead_ms / 1000, act_ms / 1000, 5, reset_s)
        rows.append({"cores": n, "realistic": duration(est.realistic_s), "worst": duration(est.worst_s),
                     "realistic_s": est.realistic_s, "worst_s": est.worst_s})
    return rows


def real_full_runs(real: dict, overhead_ms: float, act_ms: float) -> tuple[list[dict], list[dict]]:
    """The full run on the real simulator's measured costs: rendering on demand (the policy looks once per 5-step
    chunk: the cameras render once per call, physics on every step), and rendering every step."""
    on_demand = full_run_table(overhead_ms, act_ms + 1000 * real["render_s"], step_s=real["step_s"],
                               reset_s=real["reset_s"])
    every_step = full_run_table(overhead_ms, act_ms, step_s=real["step_render_s"], reset_s=real["reset_s"])
    return on_demand, every_step


def stand_in(args: argparse.Namespace) -> dict:
    """The stand-in env's figures: step costs, 1 -> 2 workers, Ray against the pool, tiny-model policy calls."""
    try:  # one thread per process, as each env worker runs: the host's cores are shared by the workers
        import torch

        torch.set_num_threads(1)
    except ImportError:
        pass
    res: dict = {"work_ms": args.work_ms, "sequences": args.sequences, "steps_per_sequence": 200}
    res["env_step_ms_bare"] = env_step_ms(0.0)
    res["env_step_ms"] = env_step_ms(args.work_ms)
    # Evaluator cost per step on a free env: chunk handling, checks, oracle, policy calls of a free scripted policy.
    res["rollout_ms_per_step_bare"] = rollout_step_ms()
    one = evaluation(args.sequences, args.work_ms, RunOptions(workers=1))
    res["one_worker"] = one
    res["one_worker_steps_per_s_ideal"] = 1000 / res["env_step_ms"]
    two = evaluation(args.sequences, args.work_ms, RunOptions(workers=2))
    res["pool_2_workers"] = two
    res["speedup_1_to_2_steady"] = two["steady_steps_per_s"] / one["steady_steps_per_s"]
    res["speedup_1_to_2_wall"] = one["wall_s"] / two["wall_s"]
    if not args.skip_ray:
        import ray

        t = time.perf_counter()
        ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
        res["ray_init_s"] = time.perf_counter() - t
        rayed = evaluation(args.sequences, args.work_ms, RunOptions(workers=2, executor="ray", serve_policy=False))
        ray.shutdown()
        res["ray_2_actors"] = rayed
        res["ray_vs_pool_steady"] = rayed["steady_steps_per_s"] / two["steady_steps_per_s"]
    if not args.skip_model:
        res["policy"] = policy_calls()
    return res


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work-ms", type=float, default=20.0, help="CPU burnt per observation (stands in for rendering)")
    ap.add_argument("--sequences", type=int, default=6)
    ap.add_argument("--skip-ray", action="store_true")
    ap.add_argument("--skip-model", action="store_true")
    ap.add_argument("--json", type=Path)
    ap.add_argument("--real", action=argparse.BooleanOptionalAction, default=None,
                    help="measure the real simulator (default: when calvin_env and calvin_sim_mini are present)")
    ap.add_argument("--only-real", action="store_true", help="only the real-simulator figures")
    args = ap.parse_args()
    if args.real is None:
        import importlib.util

        args.real = importlib.util.find_spec("calvin_env") is not None and SIM_MINI.is_dir()
    if args.only_real:
        res = real_env()
        res["full_run_on_demand"], res["full_run_every_step"] = real_full_runs(res, 0.05, 0.0)
    else:
        res = stand_in(args)
        overhead_ms = res["rollout_ms_per_step_bare"]
        act_ms = 1000 / res["policy"]["batch_1_calls_per_s"] if "policy" in res else 0.0
        res["full_run_no_policy"] = full_run_table(overhead_ms, 0.0)
        if act_ms:
            res["full_run_tiny_policy"] = full_run_table(overhead_ms, act_ms)
        if args.real:
            res["real"] = real_env()
            res["full_run_real_on_demand"], res["full_run_real_every_step"] = real_full_runs(res["real"], overhead_ms,
                                                                                             act_ms)
    print(json.dumps(res, indent=1, default=float))
    if not args.only_real:
        print("\nfull OE-CALVIN evaluation (1500 sequences, real calvin_env step 82.1 ms + measured overhead):")
        for row in res["full_run_no_policy"]:
            print(f"  {row['cores']:>3} cores: {row['realistic']:>8} realistic, {row['worst']:>8} worst case")
    if args.json:
        write_report(args.json, res)


if __name__ == "__main__":
    main()
