"""The ``tsjax`` command line: parse, check the environment, hand over to :mod:`.commands`.

Bad input of any kind (config, override, demonstration, output folder) ends with one line on
stderr naming what is wrong and exit code 2, before anything is written. This module imports
neither JAX nor MuJoCo: ``tsjax --version`` and a usage error answer at once, and MUJOCO_GL is
checked (:func:`_check_gl`) before anything imports mujoco, which raises on a value it does not
know. The commands load them.
"""

import argparse
import os
import sys
from importlib import metadata

import twospace_jax
from twospace_jax import gl_backend, progress
from twospace_jax.errors import EXIT_BAD_INPUT, EXIT_FAILED, EXIT_INTERRUPTED, AfterRunError, ConfigError, os_reason


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # argparse's own usage errors: one line, exit 2
        self.exit(EXIT_BAD_INPUT, f"tsjax: error: {message}\n")


def _version() -> str:
    """The installed distribution's version, else the package's own (a source tree on PYTHONPATH)."""
    try:
        return metadata.version("twospace_jax")
    except metadata.PackageNotFoundError:
        return twospace_jax.__version__


def _parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="tsjax", description="Robot motor-skill learning in two spaces (DMP + PI² + GMM).")
    parser.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    # Not required here: a bare `tsjax` gets the whole usage with the list of commands (see main).
    sub = parser.add_subparsers(dest="command", title="commands", metavar="COMMAND", parser_class=_Parser)
    _learning_commands(sub)
    _run_dir_commands(sub)
    return parser


def _learning_commands(sub) -> None:
    """``run``, ``resume`` and ``sweep``: the commands that learn."""
    run = sub.add_parser("run", help="learn a movement from a config")
    run.add_argument("config", nargs="?", help="YAML config (e.g. configs/scara.yaml)")
    run.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                     help="override a config value, e.g. --set pi2.noise=10 (repeatable)")
    run.add_argument("--out", help="run directory to write (default: runs/<config>-<time>)")
    run.add_argument("--overwrite", action="store_true", help="replace an existing --out directory")
    run.add_argument("--seeds", type=int, help="independent seeds, batched into one program (default 1)")
    run.add_argument("--resume", metavar="RUN_DIR", help="continue an interrupted run from its last checkpoint")
    run.add_argument("--quiet", action="store_true", help="no progress output")
    run.add_argument("--json", action="store_true", help="print the summary as JSON on stdout")

    run.add_argument("--max-batch", type=int, help="largest batch of runs per compiled call (default: all)")

    resume = sub.add_parser("resume", help="continue an interrupted run (as tsjax run --resume RUN_DIR)")
    resume.add_argument("resume", metavar="RUN_DIR", help="the run directory to continue")
    resume.add_argument("--seeds", type=int, help=argparse.SUPPRESS)  # refused unless as started, as for run
    resume.add_argument("--max-batch", type=int, help=argparse.SUPPRESS)
    resume.add_argument("--quiet", action="store_true", help="no progress output")
    resume.add_argument("--json", action="store_true", help="print the summary as JSON on stdout")
    resume.set_defaults(config=None, overrides=[], out=None, overwrite=False)

    sweep = sub.add_parser("sweep", help="a grid of settings x seeds as one program")
    sweep.add_argument("config", nargs="?", help="YAML config, or a sweep's config.yaml (its grid and seeds)")
    sweep.add_argument("--grid", action="append", default=[], metavar="KEY=V1,V2,...",
                       help="values of one key (repeatable; the grid is their product)")
    sweep.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    sweep.add_argument("--seeds", type=int, help="seeds per setting (default: 1, or the sweep config's)")
    sweep.add_argument("--resume", metavar="SWEEP_DIR", help="continue an interrupted sweep from its last checkpoint")
    sweep.add_argument("--out", help="sweep directory (default: runs/<config>-sweep-<time>)")
    sweep.add_argument("--overwrite", action="store_true")
    sweep.add_argument("--max-batch", type=int, help="largest batch of runs per compiled call")
    sweep.add_argument("--quiet", action="store_true")


def _run_dir_commands(sub) -> None:
    """``plot``, ``render``, ``eval``, ``export`` (of a run directory) and ``info``."""
    plot = sub.add_parser("plot", help="draw a run's plots into RUN_DIR/plots")
    plot.add_argument("run_dir")

    render = sub.add_parser("render", help="animate the final movement of the simulated robot")
    render.add_argument("run_dir")
    render.add_argument("--out", help="GIF (or MP4) to write (default: RUN_DIR/render.gif)")
    render.add_argument("--seed", type=int, default=0, help="which seed of the run (index)")
    render.add_argument("--fps", type=int, default=20)

    evaluate = sub.add_parser("eval", help="replay a run's learned policy at a new start and goal")
    evaluate.add_argument("run_dir")
    evaluate.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                          help="a task.* or cost.* value, e.g. --set task.goal=[0,0.5,1.2] (repeatable)")
    evaluate.add_argument("--out", help="folder to write (default: RUN_DIR-eval-<time> beside the run)")
    evaluate.add_argument("--randomize", type=int, metavar="N",
                          help="also replay on N models drawn from the config's randomize ranges "
                               "(or --set randomize.*): robustness in summary.json (docs/robustness.md)")
    evaluate.add_argument("--tolerance", type=float, default=0.01, metavar="TOL",
                          help="with --randomize: the via/goal error (m or rad) counted as within tolerance")
    _policy_option(evaluate)
    evaluate.add_argument("--quiet", action="store_true", help="no progress output")

    export = sub.add_parser("export", help="write a run's policy and joint trajectory for a controller")
    export.add_argument("run_dir")
    export.add_argument("--rate", type=float, metavar="HZ", help="samples per second (default: 1 / dmp.dt)")
    export.add_argument("--format", default="json", help="json (one file) or csv (table + .policy.json)")
    export.add_argument("--out", help="file to write (default: RUN_DIR/export.json or export.csv)")
    _policy_option(export)
    sub.add_parser("info", help="devices, versions and the compilation cache")


def _policy_option(command) -> None:
    command.add_argument("--policy", choices=("final", "best"), default="final",
                         help="the final mean policy (default) or the best one the run had (best_policy.npz)")


def _check_gl(command: str) -> None:
    """Before anything imports mujoco (which raises on a MUJOCO_GL it does not know): ``render``
    refuses an invalid MUJOCO_GL naming the valid values; other commands draw nothing and drop it."""
    if command == "render":
        gl_backend.backend()
    else:
        gl_backend.drop_invalid()


def _error(message: str, code: int) -> int:
    progress.end_bar()
    print(f"tsjax: {message}", file=sys.stderr, flush=True)
    return code


def main(argv=None) -> int:
    parser = _parser()
    args = parser.parse_args(argv)
    if args.command is None:  # a bare `tsjax`: the usage, as for any other missing argument (exit 2)
        parser.print_help(sys.stderr)
        return EXIT_BAD_INPUT
    try:
        _check_gl(args.command)
        from twospace_jax import commands  # lazy: JAX and MuJoCo load here, after MUJOCO_GL is checked

        return commands.COMMANDS[args.command](args)
    except ConfigError as err:
        return _error(f"error: {err}", EXIT_BAD_INPUT)
    except AfterRunError as err:
        return _error(f"error: {err}", EXIT_FAILED)
    except OSError as err:  # the disk, not the input: a full or read-only one, named, without a traceback
        return _error(f"error: {err.filename or 'a file'}: not written ({os_reason(err)})", EXIT_FAILED)
    except KeyboardInterrupt:
        return _error("interrupted", EXIT_INTERRUPTED)
    finally:
        progress.end_bar()


def entry() -> None:
    """The ``tsjax`` command as a process: :func:`main`, then a process that ran alone ends at
    once, its output flushed. The interpreter's teardown (freeing JAX's and MJX's objects, atexit
    hooks) took ~0.7 s of a ~10 s warm run (benchmarks/startup.py), and by then everything the
    command wrote is complete (result files are renamed into place, checkpoints saved blocking,
    JAX's cache written synchronously). A job of several processes exits the ordinary way: JAX's
    distributed client takes its leave of the others at exit."""
    code = main()
    sys.stdout.flush()
    sys.stderr.flush()
    jax = sys.modules.get("jax")
    if jax is not None and jax.distributed.is_initialized():
        sys.exit(code)
    os._exit(code)


if __name__ == "__main__":
    entry()
