"""Train one shared PPO policy on 30 Kuka arms, some of them perturbed.

    python train.py --scenario IV25            # the paper's experiment (4M env steps)
    python train.py --scenario base --preset fast
    python train.py --scenario IV25 --describe # which robots are perturbed, and how
    python train.py --resume runs/IV25-s0-...  # continue an interrupted run

Everything lands in --out (default runs/<scenario>-s<seed>-<timestamp>); see
kuka_mjx/runs/loop.py for the layout. The command is also installed as `kuka-train`.
"""

from __future__ import annotations

import argparse
import contextlib
import sys
from pathlib import Path

from kuka_mjx import cli, validate
from kuka_mjx import perturbations as pert
from kuka_mjx.envs.reach import ACTION_MODES
from kuka_mjx.runs.config import TrainConfig
from kuka_mjx.runs.rundir import check_new_run_dir, check_run_writable, check_writable_dir, remove_run_files
from kuka_mjx.stop import STOP


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    from kuka_mjx.runs.config import PRESETS

    p = cli.Parser(prog="train.py", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    # Every option defaults to None so that --resume can tell given options from defaults.
    p.add_argument("--scenario", help=f"one of {', '.join(pert.SCENARIO_NAMES)}, or {pert.GRAMMAR} (default IV25)")
    cli.add_config_option(p, "--seed", "random seed (default 0)")
    cli.add_config_option(p, "--steps", "total environment steps over all robots, e.g. 4e6 (default 4e6)")
    cli.add_config_option(p, "--robots", "number of robots sharing the policy (default 30)")
    p.add_argument(
        "--magnitude",
        type=cli.magnitude,
        help="every perturbed robot's magnitude, in its kind's unit (m, rad, a fraction or control steps: "
        "--describe shows them); default: the --magnitudes set's",
    )
    cli.add_magnitudes_option(p)
    p.add_argument(
        "--action-mode",
        choices=ACTION_MODES,
        help="full: [dx,dy,dz,dyaw]; xy-descend: the released code's (default full)",
    )
    cli.add_config_option(p, "--max-episode-steps", "episode time limit in control steps (default 1200)")
    cli.add_arm_options(p)
    cli.add_observation_option(p)
    p.add_argument(
        "--preset",
        choices=sorted(PRESETS),
        help="hyperparameters: default, paper (the paper's (40, 20) networks), fast (2M steps) or legacy "
        "(round one's dynamic arm and PPO) (default default)",
    )
    cli.add_config_option(p, "--eval-every", "environment steps between evaluations (default 4e5)")
    cli.add_config_option(p, "--eval-episodes", "deterministic evaluation episodes per robot (default 2)")
    p.add_argument("--out", type=Path, help="run directory to create (default runs/<scenario>-s<seed>-<time>)")
    p.add_argument("--resume", type=Path, metavar="DIR", help="continue the run in DIR from its newest checkpoint")
    p.add_argument("--describe", action="store_true", help="print the per-robot perturbation table and exit")
    return p.parse_args(argv)


_OPTION_FIELDS = {
    "scenario": "scenario",
    "seed": "seed",
    "steps": "total_steps",
    "robots": "robots",
    "magnitude": "magnitude",
    "magnitudes": "magnitudes",
    "action_mode": "action_mode",
    "eval_every": "eval_every",
    "eval_episodes": "eval_episodes",
    "max_episode_steps": "max_episode_steps",
    "arm": "arm",
    "observation": "observation",
    "joint_speed": "max_joint_speed",
}


def build_config(args: argparse.Namespace) -> TrainConfig:
    """The run's config from preset + options, validated; raises ValueError."""
    config = cli.config_from_options(args, _OPTION_FIELDS, args.preset)
    validate.check_config(config)  # bounds, names, and the scenario against --robots
    return config


def _check_resume_matches(args: argparse.Namespace, saved: TrainConfig) -> None:
    for opt, field in _OPTION_FIELDS.items():
        value = getattr(args, opt)
        if field == "magnitude" and value is not None and saved.magnitude is None:
            # The run used its scenario's default magnitude: a --magnitude giving the same robots matches.
            if pert.scenario(saved.scenario, saved.robots, value, saved.magnitudes) == saved.make_scenario():
                continue
        if value is not None and value != saved.get(field):
            flag = "--" + opt.replace("_", "-")
            raise ValueError(f"{flag} {value} does not match the resumed run's {saved.get(field)}")
    if args.preset is not None:
        from kuka_mjx.runs.config import PRESETS

        if saved.with_fields(**PRESETS[args.preset]) != saved:
            raise ValueError(f"--preset {args.preset} does not match the resumed run's hyperparameters")


def main(argv: list[str] | None = None) -> int:
    """train.py: 0 done, 2 bad input, an unusable run directory or a failed write (one line on
    stderr), 130 interrupted."""
    with STOP:  # Ctrl-C / SIGTERM from here on is a request seen at the next safe point
        return _main(argv)


def _main(argv: list[str] | None) -> int:
    args = parse_args(argv)
    from kuka_mjx import runs as run_io

    try:
        if args.resume is not None:
            if args.out is not None and args.out.resolve() != args.resume.resolve():
                raise ValueError("--out cannot differ from --resume (a resumed run stays in its directory)")
            config = run_io.load_resumable(args.resume)
            _check_resume_matches(args, config)
            out = args.resume
            if run_io.is_complete(out) and not args.describe:
                print(f"{out} is already complete (final.json); nothing to do")
                return 0
            if not args.describe:
                check_run_writable(out, "--resume")
        else:
            config = build_config(args)
            if args.describe:
                print(config.make_scenario().describe())
                return 0
            out = args.out or run_io.default_out_dir(config)
            check_writable_dir(out, "--out")
            check_new_run_dir(out)
        if args.describe:
            print(config.make_scenario().describe())
            return 0
    except (ValueError, TypeError, run_io.RunError) as e:
        print(f"train.py: error: {e}", file=sys.stderr)
        return 2

    existed = out.exists()
    print(f"run directory: {out}")
    run_io.enable_compilation_cache()
    try:
        STOP.raise_if_requested()
        final = run_io.train_runs([config], [out], resume=args.resume is not None)[0]
    except KeyboardInterrupt:
        if _resumable(out):
            print(f"interrupted; continue with: python train.py --resume {out}", file=sys.stderr)
        else:
            if not existed:
                remove_run_files(out)  # only what this process wrote: nothing of it can be resumed
            print("interrupted before the first checkpoint; nothing to resume (start the run again)", file=sys.stderr)
        return 130
    except run_io.RunError as e:
        print(f"train.py: error: {e}", file=sys.stderr)
        return 2
    except OSError as e:  # a full disk or a failing device while training: one line, nothing half-made kept
        where = f" {e.filename}" if e.filename else ""
        if _resumable(out):
            then = f"the newest complete checkpoint is kept; fix it and continue with: python train.py --resume {out}"
        else:
            if not existed:
                with contextlib.suppress(OSError):
                    remove_run_files(out)
            then = "nothing to resume (start the run again)"
        reason = e.strerror or " ".join(str(e).split()) or type(e).__name__
        print(f"train.py: error: cannot write{where} ({reason}); {then}", file=sys.stderr)
        return 2
    print(
        f"done in {final['wall_s']:.0f}s: success {final['all_success']:.2f} "
        f"(clean {final['clean_success']:.2f}, perturbed {final['perturbed_success']:.2f}), "
        f"score {final['all_score']:.0f}; policy in {out / 'policy'}"
    )
    return 0


def _resumable(out: Path) -> bool:
    from kuka_mjx.runs.checkpoint import verified_step
    from kuka_mjx.runs.config import RunError

    try:
        verified_step(out)
    except RunError:
        return False
    return True


if __name__ == "__main__":
    sys.exit(main())
