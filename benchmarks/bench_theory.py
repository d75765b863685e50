"""Benchmark of the theory package: the solvers at three pendulum sizes and two discounts, the kernel's memory,
and the backups, on the pendulum with 9 torques and L = 0.1 (L-inf, normalised units).

Prints, each as a ratio against a baseline timed in the same process (the CPUs are shared, so every ratio pairs
the two runs of one round, back to back, in alternating order):

1. for each size (41x41 states with an 11x11 psi grid, with 21x21 psi, and 81x81 states with 11x11 psi) and each
   gamma in {0.99, 0.999}: seconds and backups of value iteration and of ``solve``'s default solver to tol 1e-6
   (grid refinement: its seconds count the coarser grids' builds and solves, its backups the fine grid's),
   their ratio (target: >= 10x) and the largest difference of their values; the peak resident memory of building
   the kernel (in a fresh process) beside the kernel's own bytes (target: <= 1.5x at 81x81);
2. one TC backup vs one nominal backup over all psi on the 41x41 model (target: <= 1.5x);
3. the sa-rect L1 backup vs solving each inner problem as an LP with scipy's HiGHS, timed on a sample of rows
   and scaled to all S*A rows (target: >= 1000x).

A JSON record (commit, machine, threads, every round's raw numbers) goes to ``benchmarks/results/bench_theory.json``.
``--memory-only`` measures only [1]'s build peaks (record ``benchmarks/results/bench_theory_memory.json``).
Run: ``python benchmarks/bench_theory.py`` (value iteration at gamma 0.999 and 81x81 states takes hours on two
cores: pick configurations with ``--configs 41x11@0.99 41x11@0.999``); ``--small`` for a quick smoke run.
"""

from __future__ import annotations

import argparse
import multiprocessing
import time

import numpy as np
import records
import scipy.sparse as sp
from scipy.optimize import linprog

from tcmdp import Ball
from tcmdp.theory import TC, PendulumConfig, SaRect, make_pendulum, solve, value_iteration
from tcmdp.theory.inner import PaddedRows, l1_worst
from tcmdp.theory.operators import bellman, tc
from tcmdp.theory.solvers import auto_method

CONFIGS = ["41x11@0.99", "41x21@0.99", "81x11@0.99", "41x11@0.999", "41x21@0.999", "81x11@0.999"]
SMALL = ["11x3@0.99", "11x3@0.999"]


def _median_times(fns: dict, repeats: int) -> dict:
    """Interleave the callables ``repeats`` times; return each one's median wall time."""
    times = {k: [] for k in fns}
    for _ in range(repeats):
        for k, f in fns.items():
            t = time.perf_counter()
            f()
            times[k].append(time.perf_counter() - t)
    return {k: float(np.median(v)) for k, v in times.items()}


def _l1_lp(p0: np.ndarray, v: np.ndarray, budget: float) -> float:
    """``min v.p s.t. sum |p - p0| <= budget, sum p = 1, p >= 0`` as an LP in (p, t), t >= |p - p0| (sparse)."""
    S = len(v)
    eye = sp.identity(S, format="csr")
    c = np.concatenate([v, np.zeros(S)])
    A_ub = sp.vstack(
        [sp.hstack([eye, -eye]), sp.hstack([-eye, -eye]), sp.hstack([sp.csr_matrix((1, S)), np.ones((1, S))])],
        format="csr",
    )
    b_ub = np.concatenate([p0, -p0, [budget]])
    A_eq = np.concatenate([np.ones(S), np.zeros(S)])[None]
    res = linprog(c, A_ub=A_ub, b_ub=b_ub, A_eq=A_eq, b_eq=[1.0], bounds=[(0, None)] * (2 * S), method="highs")
    return float(res.fun)


def _config(text: str, n_torque: int) -> PendulumConfig:
    """``"41x11@0.99"``: 41x41 states, an 11x11 psi grid, gamma 0.99."""
    try:
        states, rest = text.split("x")
        psi, gamma = rest.split("@")
        return PendulumConfig(int(states), int(states), n_torque, int(psi), float(gamma))
    except ValueError as exc:
        raise SystemExit(f"--configs entries look like 41x11@0.99, got {text!r}") from exc


def _status_bytes(field: str) -> int:
    with open("/proc/self/status") as fh:
        return int(fh.read().split(f"{field}:")[1].split()[0]) * 1024


def _build_peak(cfg: PendulumConfig, out) -> None:
    """In a fresh process: peak resident memory added by building the model, and the kernel's bytes.

    The peak is VmHWM, this process's own high-water mark. Not ``ru_maxrss``: Linux carries it across exec from
    the parent that forked the child, so it read the parent's size (1.97x at 81x81 after the 41x21 model).
    """
    before = _status_bytes("VmRSS")
    mdp = make_pendulum(cfg)
    out.put((_status_bytes("VmHWM") - before, mdp.kernel_nbytes()))


def build_memory(cfg: PendulumConfig) -> tuple[int, int]:
    ctx = multiprocessing.get_context("spawn")
    out = ctx.Queue()
    proc = ctx.Process(target=_build_peak, args=(cfg, out))
    proc.start()
    result = out.get()
    proc.join()
    return result


def solver_rounds(cfg: PendulumConfig, rounds: int, tol: float) -> dict[str, list[float]]:
    """VI and ``solve``'s default, back to back in alternating order, ``rounds`` times on one model."""
    mdp = make_pendulum(cfg)
    problem = TC(mdp, Ball(0.1))
    raw: dict[str, list[float]] = {k: [] for k in ("vi_s", "vi_backups", "fast_s", "fast_backups", "ratio", "gap")}
    for r in range(rounds):
        runs = {}
        for name in ("vi", "fast") if r % 2 == 0 else ("fast", "vi"):
            runs[name] = value_iteration(problem, tol=tol) if name == "vi" else solve(problem, tol=tol)
        vi, fast = runs["vi"], runs["fast"]
        assert vi.converged and fast.converged
        raw["vi_s"].append(vi.seconds)
        raw["vi_backups"].append(vi.backups)
        raw["fast_s"].append(fast.seconds)
        raw["fast_backups"].append(fast.backups)
        raw["ratio"].append(vi.seconds / fast.seconds)
        raw["gap"].append(float(np.abs(vi.v - fast.v).max()))
    raw["fast_method"] = {"pi": "policy iteration", "mpi": "safeguarded MPI"}[auto_method(problem)]
    if fast.levels:
        sizes = " -> ".join(f"{_states(level)}" for level in fast.levels)
        raw["fast_method"] = f"grid refinement from {sizes} states, then {raw['fast_method']}"
        raw["coarse_backups"] = [level.backups for level in fast.levels]
    return raw


def _states(level) -> str:
    """``"21x21"``: a coarser level's state grid, from its value's length (square pendulum grids)."""
    n = round(np.sqrt(level.v.shape[-1]))
    return f"{n}x{n}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument(
        "--small", action="store_true", help="smoke run: 11x11 states, 3x3 psi (solvers), 21x21, 5x5 (backups)"
    )
    parser.add_argument("--configs", nargs="+", default=None, help=f"sizes@gamma (default {' '.join(CONFIGS)})")
    parser.add_argument("--repeats", type=int, default=15, help="backup timing repeats (default 15)")
    parser.add_argument("--solver-repeats", type=int, default=1, help="(VI, default solver) rounds (default 1)")
    parser.add_argument("--lp-sample", type=int, default=30, help="L1 rows solved by HiGHS (default 30)")
    parser.add_argument(
        "--memory-only", action="store_true", help="only the build's peak memory (record bench_theory_memory.json)"
    )
    args = parser.parse_args()
    n_torque = 5 if args.small else 9
    configs = args.configs or (SMALL if args.small else CONFIGS)
    if args.memory_only:
        memory_record(args, configs, n_torque)
        return
    rounds, targets, memory = {}, [], {}
    print(f"[1] pendulum, {n_torque} torques, TC L = 0.1, tol 1e-6: value iteration vs solve's default")
    print(
        f"{'config':<14} {'VI s':>8} {'VI backups':>10} {'default s':>9} {'backups':>8} {'VI/default':>10} "
        f"{'max gap':>8} {'build peak MiB':>14} {'kernel MiB':>10}"
    )
    for text in configs:
        cfg = _config(text, n_torque)
        memory[text], peak_target = measure_build(text, cfg)
        peak, kernel = memory[text]["build_peak_bytes"], memory[text]["kernel_bytes"]
        raw = solver_rounds(cfg, args.solver_repeats, 1e-6)
        rounds[text] = raw
        ratio = float(np.median(raw["ratio"]))
        print(
            f"{text:<14} {np.median(raw['vi_s']):>8.1f} {int(np.median(raw['vi_backups'])):>10d} "
            f"{np.median(raw['fast_s']):>9.2f} {int(np.median(raw['fast_backups'])):>8d} {ratio:>9.1f}x "
            f"{max(raw['gap']):>8.1e} {peak / 2**20:>14.0f} {kernel / 2**20:>10.0f}   ({raw['fast_method']})",
            flush=True,
        )
        targets.append(
            records.target(
                f"VI / default solver, pendulum {text}", measured=ratio, per_round=raw["ratio"], goal=10.0, op=">="
            )
        )
        targets.append(peak_target)
    backups = backup_ratios(args, n_torque)
    rounds["backups"] = backups["rounds"]
    targets += backups["targets"]
    records.write_record(
        "bench_theory",
        args=vars(args),
        threads={"numpy": 1},
        rounds=rounds,
        targets=targets,
        unit="seconds",
        extra={"memory": memory},
    )


def measure_build(text: str, cfg: PendulumConfig) -> tuple[dict, dict]:
    """The build's peak memory in a fresh process: its record entry and its target (<= 1.5x the kernel)."""
    peak, kernel = build_memory(cfg)
    entry = {"build_peak_bytes": peak, "kernel_bytes": kernel, "peak_over_kernel": peak / kernel}
    target = records.target(
        f"build peak / kernel bytes, pendulum {text}",
        measured=peak / kernel,
        per_round=[peak / kernel],
        goal=1.5,
        op="<=",
        fmt="ratio",
    )
    return entry, target


def memory_record(args: argparse.Namespace, configs: list[str], n_torque: int) -> None:
    """``--memory-only``: each configuration's build peak in a fresh process, as its own record."""
    print(f"pendulum, {n_torque} torques: peak resident memory added by building the model, in a fresh process")
    print(f"{'config':<14} {'build peak MiB':>14} {'kernel MiB':>10} {'peak / kernel':>13}")
    memory, targets = {}, []
    for text in configs:
        memory[text], target = measure_build(text, _config(text, n_torque))
        targets.append(target)
        peak, kernel = memory[text]["build_peak_bytes"], memory[text]["kernel_bytes"]
        print(f"{text:<14} {peak / 2**20:>14.0f} {kernel / 2**20:>10.0f} {peak / kernel:>12.2f}x", flush=True)
    records.write_record(
        "bench_theory_memory",
        args=vars(args),
        threads={"numpy": 1},
        rounds=memory,
        targets=targets,
        unit="bytes",
    )


def backup_ratios(args: argparse.Namespace, n_torque: int) -> dict:
    """[2] and [3]: the backups' ratios on the benchmark size (or the small one)."""
    cfg = PendulumConfig(21, 21, 5, 5, 0.99) if args.small else PendulumConfig(41, 41, n_torque, 11, 0.99)
    t = time.perf_counter()
    mdp = make_pendulum(cfg)
    print(f"pendulum {cfg.n_theta}x{cfg.n_thdot} states, {cfg.n_torque} torques, psi grid {cfg.n_psi}^2: {mdp!r}")
    print(
        f"  kernel: {mdp.kernel.nnz} non-zeros, {mdp.kernel_nbytes() / 2**20:.1f} MiB (CSR float64 + int32), "
        f"built and validated in {time.perf_counter() - t:.2f} s"
    )
    ball = Ball(0.1)
    problem = TC(mdp, ball)
    print(f"  TC neighbourhood: {problem.nbhd.mode} min-filter, half-widths {problem.nbhd.half_width.tolist()}")
    v = np.random.default_rng(0).random((mdp.G, mdp.S)) / (1 - mdp.gamma)

    # 2. TC backup vs nominal backup over all psi.
    med = _median_times({"nominal": lambda: bellman(mdp, v), "tc": lambda: tc(mdp, v, problem.nbhd)}, args.repeats)
    tc_ratio = med["tc"] / med["nominal"]
    print(
        f"\n[2] backup over all psi: nominal {med['nominal'] * 1e3:.1f} ms, TC {med['tc'] * 1e3:.1f} ms "
        f"-> TC / nominal = {tc_ratio:.2f}x (target <= 1.5x)"
    )

    # 3. sa-rect L1 backup vs HiGHS LPs on a sample of rows.
    budget = 0.2
    l1 = SaRect(mdp, "l1", budget)
    v_s = v[0]
    med = _median_times({"l1": lambda: l1.backup(v_s)}, args.repeats)
    rows = np.random.default_rng(1).choice(mdp.S * mdp.A, size=args.lp_sample, replace=False)
    dense = l1.rows.to_csr()[rows].toarray()
    t = time.perf_counter()
    lp_values = np.array([_l1_lp(p0, v_s, budget) for p0 in dense])
    lp_s = (time.perf_counter() - t) / len(rows)
    ours = l1_worst(PaddedRows(l1.rows.idx[rows], l1.rows.prob[rows], mdp.S), v_s, budget)[0]
    scaled = lp_s * mdp.S * mdp.A
    lp_ratio = scaled / med["l1"]
    print(
        f"[3] sa-rect L1 backup ({mdp.S * mdp.A} rows): {med['l1'] * 1e3:.1f} ms; HiGHS {lp_s * 1e3:.1f} ms per "
        f"row x {mdp.S * mdp.A} rows = {scaled:.0f} s -> LP / sort = {scaled / med['l1']:.0f}x (target >= 1000x); "
        f"max |LP - sort| = {np.abs(lp_values - ours).max():.1e}"
    )
    return {
        "rounds": {"tc_over_nominal": [tc_ratio], "l1_lp_over_sort": [lp_ratio]},
        "targets": [
            records.target("TC backup / nominal backup", measured=tc_ratio, per_round=[tc_ratio], goal=1.5, op="<="),
            records.target("HiGHS LP / sort, sa-rect L1", measured=lp_ratio, per_round=[lp_ratio], goal=1000, op=">="),
        ],
    }


if __name__ == "__main__":
    main()
