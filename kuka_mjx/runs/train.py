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
import dataclasses
import sys
from pathlib import Path

from kuka_mjx import cli
from kuka_mjx import perturbations as pert
from kuka_mjx import runs as run_io
from kuka_mjx.runs import options
from kuka_mjx.runs.checkpoint import verified_step
from kuka_mjx.runs.config import PRESETS, RunError, TrainConfig, field_types
from kuka_mjx.runs.loop import reexport_policy
from kuka_mjx.runs.rundir import (
    check_new_run_dir,
    check_not_in_use,
    check_run_writable,
    check_writable_dir,
    remove_run_files,
)
from kuka_mjx.stop import STOP


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = cli.Parser(prog="train.py", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    # Every option defaults to None so that --resume can tell given options from defaults.
    p.add_argument("--scenario", help=f"one of {', '.join(pert.SCENARIO_NAMES)}, or {pert.GRAMMAR} (default IV25)")
    cli.add_config_option(p, "--seed", "random seed (default 0)")
    p.add_argument(
        "--magnitude",
        type=cli.magnitude,
        help="every perturbed robot's magnitude, in its kind's unit (m, rad, a fraction or control steps: "
        "--describe shows them); default: the --magnitudes set's",
    )
    options.add_run_options(p)
    p.add_argument("--out", type=Path, help="run directory to create (default runs/<scenario>-s<seed>-<time>)")
    p.add_argument("--resume", type=Path, metavar="DIR", help="continue the run in DIR from its newest checkpoint")
    p.add_argument("--describe", action="store_true", help="print the per-robot perturbation table and exit")
    p.add_argument("--fields", action="store_true", help="list every field --set takes, with its default, and exit")
    return p.parse_args(argv)


_OPTION_FIELDS = {"scenario": "scenario", "seed": "seed", "magnitude": "magnitude", **options.SHARED}


def build_config(args: argparse.Namespace) -> TrainConfig:
    """The run's config from preset, --set and options, validated; raises ValueError or TypeError."""
    return options.config_from(args, _OPTION_FIELDS)


def fields_text() -> str:
    """Every flat field with its type and default: what --set takes."""
    defaults = TrainConfig().flat()
    types = field_types()
    width = max(map(len, defaults))
    return "\n".join(f"{k:<{width}}  {options.type_text(types[k])}  (default {options.value_text(v)})"
                     for k, v in defaults.items())  # fmt: skip


def _check_resume_matches(args: argparse.Namespace, saved: TrainConfig) -> None:
    for opt, field in _OPTION_FIELDS.items():
        value = getattr(args, opt)
        if field == "magnitude" and value is not None and saved.magnitude is None:
            # The run used its scenario's default magnitude: a --magnitude giving the same robots matches.
            if dataclasses.replace(saved, magnitude=value).make_scenario() == saved.make_scenario():
                continue
        if value is not None and value != saved.get(field):
            flag = "--" + opt.replace("_", "-")
            raise ValueError(f"{flag} {value} does not match the resumed run's {saved.get(field)}")
    for field, value in args.overrides or []:
        if value != saved.get(field):
            raise ValueError(f"--set {field}={options.value_text(value)} does not match the resumed run's "
                             f"{options.value_text(saved.get(field))}")  # fmt: skip
    if args.preset is not None and saved.with_fields(**PRESETS[args.preset]) != saved:
        raise ValueError(f"--preset {args.preset} does not match the resumed run's hyperparameters")


def main(argv: list[str] | None = None) -> int:
    """train.py: 0 done, 2 bad input, an unusable run directory or a failed write (one line on
    stderr), 130 interrupted."""
    with STOP:  # Ctrl-C / SIGTERM from here on is a request seen at the next safe point
        return _main(argv)


def _main(argv: list[str] | None) -> int:
    args = parse_args(argv)
    if args.fields:
        print(fields_text())
        return 0
    try:
        if args.resume is not None:
            if args.out is not None and args.out.resolve() != args.resume.resolve():
                raise ValueError("--out cannot differ from --resume (a resumed run stays in its directory)")
            if not args.describe:  # before its files: a running process may not have written them yet
                check_not_in_use(args.resume)
            config = run_io.load_resumable(args.resume)
            _check_resume_matches(args, config)
            out = args.resume
            if run_io.is_complete(out) and not args.describe:
                if (out / "policy").exists():
                    print(f"{out} is already complete (final.json); nothing to do")
                    return 0
                check_run_writable(out, "--resume")
                print(f"{out} is complete but its policy/ is gone: exporting it again")
                try:
                    with run_io.lock_runs([out]):
                        print(f"wrote {reexport_policy(out)} from the newest checkpoint")
                except OSError as e:  # a full disk: the file named, the checkpoint untouched
                    raise RunError(f"cannot write {e.filename or out / 'policy'} ({e.strerror or e})") from e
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
    try:
        verified_step(out)
    except RunError:
        return False
    return True


if __name__ == "__main__":
    sys.exit(main())
