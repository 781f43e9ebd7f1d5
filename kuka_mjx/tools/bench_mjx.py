"""The MJX reach env measured: its training env's step with random actions at a number of robots
(`measure_env`), and one batch step broken into its parts, each compiled and timed alone
(`profile_parts`)."""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import mujoco
from mujoco import mjx

from kuka_mjx import perturbations as pert
from kuka_mjx.envs.reach import ReachEnv, ik_joint_step, rate_limit
from kuka_mjx.envs.wrappers import training_env
from kuka_mjx.tools.bench_plan import Plan, scenario_for
from kuka_mjx.tools.bench_timing import block, compile_aot, time_loop

# -- MJX reach env ------------------------------------------------------------------


def measure_env(env: ReachEnv, robots: int, plan: Plan, seed: int = 0) -> dict[str, Any]:
    """Env-steps/s of `the training env's step` with random actions, `plan.env_steps` steps per call."""
    batch = training_env(env, scenario_for(robots).stacked(env.sensor_size))
    k_reset, k_act = jax.random.split(jax.random.PRNGKey(seed))
    state = block(jax.jit(batch.reset)(k_reset))
    # Drawn once outside the timed program, so the figure is the env's, not the RNG's.
    actions = jax.random.uniform(k_act, (plan.env_steps, robots, env.action_size), minval=-1.0, maxval=1.0)

    def rollout(state: Any, actions: jax.Array) -> Any:
        return jax.lax.scan(lambda s, a: (batch.step(s, a), None), state, actions)[0]

    compiled, compile_s = compile_aot(rollout, state, actions)
    t0 = time.perf_counter()
    state = block(compiled(state, actions))
    first_call_s = time.perf_counter() - t0
    cpu0 = time.process_time()
    state, calls, elapsed = time_loop(lambda s: compiled(s, actions), state, plan.env_seconds)
    cores_busy = (time.process_time() - cpu0) / elapsed  # all of this process's threads
    return {
        "robots": robots,
        "scenario": scenario_for(robots).name,
        "steps_per_call": plan.env_steps,
        "compile_s": compile_s,
        "first_call_s": first_call_s,
        "calls": calls,
        "env_steps_per_s": robots * plan.env_steps * calls / elapsed,
        "cores_busy": cores_busy,
        "nonfinite_resets": float(jnp.sum(state.info["nonfinite_resets"])),
    }


# -- profile ------------------------------------------------------------------------


def read_leaves(f: Callable[[Any], Any], x: Any) -> list[bool]:
    """For each leaf of `x`: does `f` read it (use it as an operand), not just pass it through?"""
    from jax.extend.core import Literal

    closed = jax.make_jaxpr(f)(x)
    used = {id(v) for eqn in closed.jaxpr.eqns for v in eqn.invars if not isinstance(v, Literal)}
    return [id(v) in used for v in closed.jaxpr.invars]


def nudger(f: Callable[[Any], Any], x: Any) -> Callable[[Any, jax.Array], Any]:
    """A function adding `1e-9 * i` to every floating leaf of `x` that `f` reads.

    A part timed alone in a loop does not produce the inputs it reads (IK alone does not
    move the arm, so the poses it reads never change): XLA would hoist it out of the loop
    as invariant and time nothing. Changing exactly those inputs each iteration keeps the
    part inside the loop at the cost of one add per input element.
    """
    leaves, treedef = jax.tree.flatten(x)
    mask = [r and jnp.issubdtype(leaf.dtype, jnp.floating) for r, leaf in zip(read_leaves(f, x), leaves)]

    def nudge(x: Any, i: jax.Array) -> Any:
        eps = 1e-9 * i.astype(jnp.float32)
        flat = jax.tree.leaves(x)
        return jax.tree.unflatten(
            treedef, [leaf + eps.astype(leaf.dtype) if m else leaf for leaf, m in zip(flat, mask)]
        )

    return nudge


RNG_LABEL = "random numbers alone (the key splits and uniform draws of batch step, env step, reset)"


def rng_draws(keys: jax.Array) -> jax.Array:
    """The threefry work one batch step does per robot, on its own: what env.step splits and
    draws (3-way split, 3 + 9 uniform noise draws), the training env's step's split and the reset's
    3-way split and block-pose draw (computed every step for every robot, used on reset)."""

    def one(key: jax.Array) -> jax.Array:
        k_batch, k_fresh = jax.random.split(key)
        k_next, k_act, k_obs = jax.random.split(k_batch, 3)
        _, k_block, k_obs0 = jax.random.split(k_fresh, 3)
        draws = (jax.random.uniform(k_act, (3,)).sum() + jax.random.uniform(k_obs, (9,)).sum()) * 1e-30
        draws = draws + (jax.random.uniform(k_block, (3,)).sum() + jax.random.uniform(k_obs0, (9,)).sum()) * 1e-30
        # Fold the draws into the carried key so none of them is dead code.
        return jax.random.fold_in(k_next, (draws > 1.0).astype(jnp.uint32))

    return jax.vmap(one)(keys)


def profile_parts(env: ReachEnv, plan: Plan, seed: int = 0) -> dict[str, Any]:
    """Milliseconds per batch step of each part of `the training env's step` at `plan.profile_robots`.

    Each part is vmapped over the robots and run `profile_steps` times inside one
    `fori_loop`, compiled on its own; the cost of the loop and the input nudge alone is
    subtracted.
    Parts compiled alone fuse differently than inside the full step, so they need not add
    up to it exactly; the "sum" rows show by how much.
    """
    n, steps = plan.profile_robots, plan.profile_steps
    m = env.mjx_model
    batch = training_env(env, scenario_for(n).stacked(env.sensor_size))
    k_reset, k_act = jax.random.split(jax.random.PRNGKey(seed))
    state = block(jax.jit(batch.reset)(k_reset))
    action = jax.random.uniform(k_act, (n, env.action_size), minval=-1.0, maxval=1.0)
    # Timed from fresh episodes: MJX's smooth stages have no data-dependent branches, and
    # AutoReset computes the reset path every step, so warming up into mid-motion would
    # only cost another compile.
    data = state.pipeline_state
    target, target_yaw = state.info["target"], state.info["target_yaw"]

    # Both arms' parts are timed, whichever `env` steps: the kinematic arm (the default) and the
    # dynamic arm's physics stages, for the table of what each costs.
    kinematic, dynamic = (
        env if env.config.arm == arm else ReachEnv(dataclasses.replace(env.config, arm=arm))  # type: ignore[arg-type]
        for arm in ("kinematic", "dynamic")
    )

    def ik_step(d: mjx.Data, target: jax.Array, target_yaw: jax.Array) -> jax.Array:
        q = d.qpos[: env.ids.nq_arm]
        return q + ik_joint_step(env.config, env.ids.read(d), target, target_yaw, q, env.home_qpos, jnp)

    def ik_only(d: mjx.Data) -> mjx.Data:
        return d.replace(ctrl=jax.vmap(ik_step)(d, target, target_yaw))

    def ik(d: mjx.Data) -> mjx.Data:
        joint_targets = jax.vmap(ik_step)(d, target, target_yaw)
        return d.replace(ctrl=rate_limit(dynamic.config, env.mj_model, d.ctrl, joint_targets, jnp))

    no_error, unit_gain = jnp.zeros(pert.JOINTS), jnp.ones(pert.JOINTS)  # a clean robot's readings and gain

    def kinematic_arm(d: mjx.Data) -> mjx.Data:
        arm_step = lambda d, t, y: kinematic._arm_step(d, t, y, no_error, no_error, unit_gain)  # noqa: E731
        return jax.vmap(arm_step)(d, target, target_yaw)

    def stage(f: Callable[[Any, mjx.Data], mjx.Data]) -> Callable[[mjx.Data], mjx.Data]:
        return jax.vmap(lambda d: f(m, d))

    def physics(d: mjx.Data) -> mjx.Data:
        return jax.vmap(lambda d: dynamic._physics_step(d, no_error))(d)

    def acceleration(d: mjx.Data) -> mjx.Data:
        return jax.vmap(lambda d: mjx.fwd_acceleration(m, d))(d)

    def euler(d: mjx.Data) -> mjx.Data:
        return jax.vmap(lambda d: mjx.euler(m, d.replace(qacc=d.qacc_smooth)))(d)

    def crb_factor(d: mjx.Data) -> mjx.Data:
        return jax.vmap(lambda d: mjx.factor_m(m, mjx.crb(m, d)))(d)

    # Issue 13: a base calibration error as model data (each robot its own body_pos, MuJoCo
    # Playground's domain-randomisation pattern) instead of BF's offset on the fingertip.
    base = mujoco.mj_name2id(env.mj_model, mujoco.mjtObj.mjOBJ_BODY, "base")
    body_pos = jnp.broadcast_to(m.body_pos, (n, *m.body_pos.shape)).at[:, base, :2].add(0.005)
    per_robot_model = m.tree_replace({"body_pos": body_pos})
    model_axes = jax.tree.map(lambda _: None, m).tree_replace({"body_pos": 0})

    def kinematics_batched_model(d: mjx.Data) -> mjx.Data:
        return jax.vmap(mjx.kinematics, in_axes=(model_axes, 0))(per_robot_model, d)

    # (key, label, function of the batched data) — stages in the order _physics_step runs them.
    data_parts: list[tuple[str, str, Callable[[mjx.Data], mjx.Data]]] = [
        ("physics.fwd_actuation", "mjx.fwd_actuation", stage(mjx.fwd_actuation)),
        ("physics.fwd_acceleration", "mjx.fwd_acceleration", acceleration),
        ("physics.euler", "mjx.euler", euler),
        ("physics.kinematics", "mjx.kinematics (in fwd_position)", stage(mjx.kinematics)),
        (
            "kinematics_batched_model",
            "mjx.kinematics on a per-robot model (base position as model data, not BF's offset)",
            kinematics_batched_model,
        ),
        ("physics.com_pos", "mjx.com_pos (in fwd_position)", stage(mjx.com_pos)),
        ("physics.camlight", "mjx.camlight (in fwd_position; 2 cameras, 2 lights)", stage(mjx.camlight)),
        ("physics.crb_factor_m", "mjx.crb + factor_m (in fwd_position)", crb_factor),
        (
            "physics.make_constraint",
            "mjx.make_constraint (in fwd_position; joint-limit rows)",
            stage(mjx.make_constraint),
        ),
        ("physics.transmission", "mjx.transmission (in fwd_position)", stage(mjx.transmission)),
        ("physics.fwd_position", "mjx.fwd_position (all of the above rows in it)", stage(mjx.fwd_position)),
        ("physics.fwd_velocity", "mjx.fwd_velocity", stage(mjx.fwd_velocity)),
        ("physics", "dynamic arm: physics step (ReachEnv._physics_step, all of the above)", physics),
        ("ik", "dynamic arm: IK + rate limit", ik),
        ("ik_only", "IK alone (one DLS step: Jacobian, 6x6 solve, null space; both arms)", ik_only),
        ("kinematic_arm", "kinematic arm step: IK + position law + mjx.kinematics (the default)", kinematic_arm),
    ]

    def timed(run: Callable[[Any], Any], carry: Any) -> tuple[float, float]:
        compiled, compile_s = compile_aot(run, carry)
        carry = block(compiled(carry))
        _, calls, elapsed = time_loop(compiled, carry, plan.profile_seconds)
        return elapsed / calls / steps * 1e3, compile_s

    def loop(f: Callable[[Any], Any], nudge: Callable[[Any, jax.Array], Any]) -> Callable[[Any], Any]:
        return lambda x: jax.lax.fori_loop(0, steps, lambda i, x: f(nudge(x, i)), x)

    def wanted(key: str) -> bool:
        return plan.profile_only is None or key in plan.profile_only

    def nothing(x: Any) -> Any:
        return x

    keys = jax.random.split(k_act, n)
    rows: dict[str, dict[str, Any]] = {}
    overheads = []
    for key, label, f, carry in [(k, lb, f, data) for k, lb, f in data_parts] + [("rng", RNG_LABEL, rng_draws, keys)]:
        if not wanted(key):
            continue
        nudge = nudger(f, carry)
        base_ms, _ = timed(loop(nothing, nudge), carry)  # the loop and the nudge alone
        ms, compile_s = timed(loop(f, nudge), carry)
        overheads.append(base_ms)
        rows[key] = {"label": label, "ms_per_step": max(ms - base_ms, 0.0), "compile_s": compile_s}
    # ReachEnv.step carries fewer info/metrics fields than the wrappers add: its own state. The
    # batch-wide in_use flags, as RobotBatch passes them (per-robot flags would run every branch).
    perts = scenario_for(n).stacked(env.sensor_size)
    in_use = pert.in_use(perts)
    env_step = jax.vmap(lambda s, a: env.step(s, a, in_use))
    env_state = (
        jax.jit(jax.vmap(lambda k, p: env.reset_perturbed(k, p, in_use=in_use)))(jax.random.split(k_reset, n), perts)
        if wanted("env_step")
        else None
    )
    for key, label, f, carry in (
        (
            "env_step",
            "env step (vmap ReachEnv.step: IK, physics, observation, reward)",
            lambda s: env_step(s, action),
            env_state,
        ),
        (
            "batch_step",
            "batch step (the training env's step: + auto-reset, finite checks)",
            lambda s: batch.step(s, action),
            state,
        ),
    ):
        if not wanted(key):
            continue
        ms, compile_s = timed(lambda s, f=f: jax.lax.fori_loop(0, steps, lambda _, s: f(s), s), carry)
        rows[key] = {"label": label, "ms_per_step": ms, "compile_s": compile_s}

    def ms(*keys: str) -> list[float] | None:
        return [rows[k]["ms_per_step"] for k in keys] if all(k in rows for k in keys) else None

    physics_stages = [f"physics.{k}" for k in ("fwd_actuation", "fwd_acceleration", "euler")]
    physics_stages += ["physics.fwd_position", "physics.fwd_velocity"]
    position_stages = ("kinematics", "com_pos", "camlight", "crb_factor_m", "make_constraint", "transmission")
    sums = {
        "physics.sum_of_stages": ms(*physics_stages),
        "physics.fwd_position.sum_of_stages": ms(*[f"physics.{k}" for k in position_stages]),
    }
    derived = {k: sum(v) for k, v in sums.items() if v is not None}
    arm_parts = ("kinematic_arm",) if env.config.arm == "kinematic" else ("physics", "ik")
    if (x := ms("env_step", *arm_parts)) is not None:
        derived["task_rest"] = max(x[0] - sum(x[1:]), 0.0)
    if (x := ms("batch_step", "env_step")) is not None:
        derived["auto_reset"] = max(x[0] - x[1], 0.0)
    total = rows["batch_step"]["ms_per_step"] if "batch_step" in rows else None
    for row in rows.values():
        row["share_of_batch_step"] = row["ms_per_step"] / total if total else None
        row["env_steps_per_s_if_alone"] = n / (row["ms_per_step"] * 1e-3) if row["ms_per_step"] > 0 else None
    return {
        "robots": n,
        "arm": env.config.arm,
        "steps_per_call": steps,
        "loop_overhead_ms_per_step": max(overheads, default=0.0),
        "parts": rows,
        "derived_ms_per_step": derived,
        "derived_share_of_batch_step": {k: v / total if total else None for k, v in derived.items()},
    }
