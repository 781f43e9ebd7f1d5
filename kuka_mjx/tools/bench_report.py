"""A benchmark run's result (kuka_mjx.tools.bench.run) as Markdown: the throughput table, the
side-by-side ratios and the profile's table."""

from __future__ import annotations

from typing import Any

from kuka_mjx.tools.bench_plan import SKIPPED_PYBULLET


def _n(x: float) -> str:
    """A rate with thousands separators, no decimals."""
    return f"{x:,.0f}"


def _robots(n: int) -> str:
    """`1 robot`, `1,024 robots`: a count of robots in words."""
    return f"{n:,} robot" + ("" if n == 1 else "s")


def to_markdown(r: dict[str, Any]) -> str:
    """The benchmark as Markdown tables."""
    cmj, pyb, ppo, prof, rat = r["cmujoco"], r["pybullet"], r["ppo"], r["profile"], r["ratios"]
    v = r["versions"]
    lines = [
        f"Benchmark {r['date']}: {r['machine']['cores']} cores ({r['machine']['processor']}), "
        f"jax {v['jax']}, mujoco {v['mujoco']}, mujoco-mjx {v['mujoco-mjx']}; load average at start "
        f"{', '.join(f'{x:.1f}' for x in r['machine']['load_average_at_start'] or [])}; run took {r['wall_s']:.0f} s.",
        "",
        "| what | env-steps/s | compile s | cores busy | vs C-MuJoCo limit | vs PyBullet (step only) |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    limit = cmj["limit_steps_per_s"]

    def row(what: str, rate: float | str, compile_s: float | None = None, busy: float | None = None) -> None:
        if isinstance(rate, str):  # a skipped section
            lines.append(f"| {what} | {rate} | - | - | - | - |")
            return
        pb = f"{rate / pyb['step_only_steps_per_s']:.1f}x" if isinstance(pyb, dict) else "-"
        comp = f"{compile_s:.1f}" if compile_s is not None else "-"
        cores = f"{busy:.2f}" if busy is not None else "-"
        lines.append(f"| {what} | {_n(rate)} | {comp} | {cores} | {100 * rate / limit:.1f} % | {pb} |")

    for e in r["mjx_env"]:
        row(
            f"MJX reach env, {_robots(e['robots'])} ({e['scenario']})",
            e["env_steps_per_s"],
            e["compile_s"],
            e["cores_busy"],
        )
    for a in r.get("arms", []):
        row(
            f"MJX reach env, {_robots(a['robots'])}, `--arm {a['arm']}`",
            a["env_steps_per_s"],
            a["compile_s"],
            a["cores_busy"],
        )
    if isinstance(ppo, dict):
        what = f"PPO training, {_robots(ppo['robots'])} ({ppo['scenario']})"
        row(what, ppo["env_steps_per_s"], ppo["compile_s"], ppo["cores_busy"])
        if "ppo_batched" in r:
            b = r["ppo_batched"]
            what = f"PPO training, {_robots(b['robots'])} x {b['runs']} runs in one program ({b['scenario']})"
            row(what, b["env_steps_per_s"], b["compile_s"], b["cores_busy"])
        if "ppo_processes" in r:
            pp = r["ppo_processes"]
            what = f"PPO training, {_robots(pp['robots'])}, 1 run in each of {pp['processes']} processes at once"
            row(what, pp["env_steps_per_s"], busy=pp["cores_busy"])
    else:
        row("PPO training", ppo)
    row("C MuJoCo mj_step, 1 thread", cmj["single_thread_steps_per_s"], busy=1.0)
    row(f"**C MuJoCo limit** (1 thread x {cmj['cores']} cores)", limit)
    row(f"C MuJoCo mj_step, {cmj['cores']} processes at once (measured)", cmj["multiprocess_steps_per_s"])
    if cmj.get("rollout_single_thread_steps_per_s"):
        row(
            "C MuJoCo mujoco.rollout (stepping loop in C), 1 thread", cmj["rollout_single_thread_steps_per_s"], busy=1.0
        )
    if "kinematic_single_thread_steps_per_s" in cmj:
        row(
            "C MuJoCo, the kinematic arm's work (mj_kinematics + mj_jacSite + 6x6 Cholesky solve), 1 thread",
            cmj["kinematic_single_thread_steps_per_s"],
            busy=1.0,
        )
        row(f"**C MuJoCo kinematic limit** (1 thread x {cmj['cores']} cores)", cmj["kinematic_limit_steps_per_s"])
        twin = "C-MuJoCo twin env (MujocoReach: the same work, task math in numpy), 1 thread"
        row(twin, cmj["twin_single_thread_steps_per_s"], busy=1.0)
    if isinstance(pyb, dict):
        row("PyBullet KukaGymEnv, 1 process, step() only", pyb["step_only_steps_per_s"], busy=1.0)
        what = f"PyBullet KukaGymEnv, 1 process, with resets + scripted grasps ({pyb['episodes_ended']} episodes ended)"
        row(what, pyb["env_steps_per_s"], busy=1.0)
    else:
        row("PyBullet KukaGymEnv", pyb)
    lines.append("")
    if "arms_kinematic_vs_dynamic" in r:
        lines += [f"Kinematic arm vs dynamic arm, side by side: **{r['arms_kinematic_vs_dynamic']:.2f}x**.", ""]
    if isinstance(ppo, dict):
        gains = [
            f"{r[k][n]} {what} vs 1 run in one: **{r[k]['env_steps_per_s'] / ppo['env_steps_per_s']:.2f}x**"
            for k, n, what in (("ppo_batched", "runs", "runs batched"), ("ppo_processes", "processes", "processes"))
            if k in r
        ]
        if gains:
            lines += [f"PPO training, side by side: {'; '.join(gains)}.", ""]
    if isinstance(ppo, dict):
        share = (
            f"; {100 * ppo['fraction_of_env_rate']:.0f} % of the bare env rate" if "fraction_of_env_rate" in ppo else ""
        )
        lines += [
            f"PPO: time to the first training step {ppo['time_to_first_update_s']:.1f} s (construct "
            f"{ppo['construct_s']:.1f} + init {ppo['init_s']:.1f} + compile {ppo['compile_s']:.1f} + first update "
            f"{ppo['first_update_s']:.1f}); {ppo['steps_per_update']:,} env steps per update, evaluation "
            f"excluded{share}.",
            "",
        ]
    pb_text = (
        f"**{rat['vs_pybullet_step_only']:.1f}x** step() only, {rat['vs_pybullet_with_episodes']:.1f}x with "
        f"episodes (target {rat['target_vs_pybullet']:.0f}x)"
        if isinstance(pyb, dict)
        else SKIPPED_PYBULLET
    )
    lines += [
        f"Ratios at {_robots(rat['robots'])}: MJX / C-MuJoCo limit = **{100 * rat['vs_cmujoco_limit']:.1f} %** "
        f"(target {100 * rat['target_vs_cmujoco_limit']:.0f} %; {100 * rat['vs_cmujoco_multiprocess']:.1f} % of the "
        f"measured multi-process rate); MJX / C-MuJoCo kinematic limit (the same work) = "
        f"**{100 * rat['vs_cmujoco_kinematic_limit']:.1f} %**; MJX / PyBullet single process = {pb_text}.",
        "",
        f"Where the time goes at {_robots(prof['robots'])}, {prof.get('arm', 'kinematic')} arm (each part compiled "
        f"alone, {prof['steps_per_call']} steps per call; loop overhead "
        f"{prof['loop_overhead_ms_per_step']:.2f} ms/step subtracted):",
        "",
        "| part | ms per batch step | share of batch step | env-steps/s if alone |",
        "|---|---:|---:|---:|",
    ]

    def pct(x: float | None) -> str:
        return f"{100 * x:.0f} %" if x is not None else "-"

    for row in prof["parts"].values():
        alone = _n(row["env_steps_per_s_if_alone"]) if row["env_steps_per_s_if_alone"] else "-"
        lines.append(f"| {row['label']} | {row['ms_per_step']:.2f} | {pct(row['share_of_batch_step'])} | {alone} |")
    labels = {
        "physics.sum_of_stages": "sum of the 5 physics stages timed alone",
        "physics.fwd_position.sum_of_stages": "sum of the fwd_position stages timed alone",
        "task_rest": "rest of env step (observation, reward, perturbation noise) = env - "
        + ("kinematic arm step" if prof.get("arm", "kinematic") == "kinematic" else "physics - IK"),
        "auto_reset": "auto-reset and finite checks = batch - env",
    }
    for key, ms in prof["derived_ms_per_step"].items():
        lines.append(f"| {labels[key]} | {ms:.2f} | {pct(prof['derived_share_of_batch_step'][key])} | - |")
    return "\n".join(lines) + "\n"
