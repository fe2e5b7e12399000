"""The ``tsjax`` command line. Host code only: parse, validate, call the library, report.

Bad input of any kind (config, override, demonstration, output folder) ends with one line on
stderr naming what is wrong and exit code 2, before anything is written.
"""

import argparse
import json
import os
import shlex
import shutil
import sys
from pathlib import Path

from twospace_jax import gl_backend
from twospace_jax.errors import EXIT_BAD_INPUT, EXIT_FAILED, EXIT_INTERRUPTED, ConfigError


class _AfterRunError(Exception):
    """A step after the run's results were written failed (its plots): one line, exit EXIT_FAILED."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # argparse's own usage errors: one line, exit 2
        self.exit(EXIT_BAD_INPUT, f"tsjax: error: {message}\n")


def _version() -> str:
    """The installed distribution's version, else the package's own (a source tree on PYTHONPATH)."""
    from importlib import metadata

    try:
        return metadata.version("twospace_jax")
    except metadata.PackageNotFoundError:
        import twospace_jax

        return twospace_jax.__version__


def _parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="tsjax", description="Robot motor-skill learning in two spaces (DMP + PI² + GMM).")
    parser.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    # Not required here: a bare `tsjax` gets the whole usage with the list of commands (see main).
    sub = parser.add_subparsers(dest="command", title="commands", metavar="COMMAND", parser_class=_Parser)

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
    evaluate.add_argument("--quiet", action="store_true", help="no progress output")

    export = sub.add_parser("export", help="write a run's policy and joint trajectory for a controller")
    export.add_argument("run_dir")
    export.add_argument("--rate", type=float, metavar="HZ", help="samples per second (default: 1 / dmp.dt)")
    export.add_argument("--format", default="json", help="json (one file) or csv (table + .policy.json)")
    export.add_argument("--out", help="file to write (default: RUN_DIR/export.json or export.csv)")

    sub.add_parser("info", help="devices, versions and the compilation cache")
    return parser


def _cache_dir() -> Path:
    return Path(os.environ.get("TSJAX_CACHE_DIR", Path.home() / ".cache" / "twospace_jax" / "xla"))


def setup_jax() -> None:
    """Multi-host start-up where a cluster set it up, and the persistent compilation cache, so a
    repeated run starts warm (DESIGN §5); before anything compiles (``tsjax run``: before prepare).

    Every program is cached, however fast it compiled: the ~170 eager operations of a SCARA run's
    host code (prepare, scoring) compile in ~25 ms each on the 2-core CPU and read back in ~2
    (benchmarks/startup.py: ~3 s of a warm run). The traced form of the two large programs is
    kept there too (:mod:`twospace_jax.aot`)."""
    import jax

    from twospace_jax import cluster

    cluster.initialize()
    jax.config.update("jax_compilation_cache_dir", str(_cache_dir()))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)


_BAR = {}  # "stream": the stream whose last line is a progress bar not yet ended by a newline


def _end_bar() -> None:
    """End an open progress-bar line, so that what is printed next starts a line of its own."""
    stream = _BAR.pop("stream", None)
    if stream is not None:
        print(file=stream, flush=True)


def _columns(stream) -> int:
    """The width of the terminal ``stream`` shows on (COLUMNS, else 80, where it cannot say)."""
    try:
        columns = os.get_terminal_size(stream.fileno()).columns
    except (AttributeError, OSError, ValueError):
        columns = shutil.get_terminal_size().columns
    return columns if columns > 0 else 80  # some pseudo-terminals report 0


def _say(quiet: bool, stream=None):
    """Progress messages on ``stream`` (default: stderr), one per line.

    On a terminal the progress bar (messages starting with "[") is redrawn in place: back to the
    line's start and cleared to its end each time, so a shorter line leaves nothing of a longer
    one, and cut to the terminal's width, as a wrapped line could not be redrawn. Elsewhere (a log
    file) every message is a plain line, with no control characters.
    """
    if quiet:
        return lambda msg: None
    stream = sys.stderr if stream is None else stream
    redraw = stream.isatty()

    def say(msg: str) -> None:
        if redraw and msg.startswith("["):
            print("\r\x1b[K" + msg[: _columns(stream) - 1], end="", file=stream, flush=True)
            _BAR["stream"] = stream
            return
        _end_bar()
        print(msg, file=stream, flush=True)

    return say


def _max_batch(value):
    if value is not None and value < 1:
        raise ConfigError(f"--max-batch: expected a positive integer, got {value}")
    return value


def cmd_run(args) -> int:
    import jax

    from twospace_jax import checkpoint, cluster, memory, playback, reach, rundir, runner, summary
    from twospace_jax import config as config_lib
    from twospace_jax import problem as problem_lib
    from twospace_jax import robot as robot_lib
    from twospace_jax.sim import mjx as mjx_sim

    setup_jax()  # before any JAX computation (prepare's): a job of several processes starts here
    cfg, seeds, max_batch, out = _resumed(args) if args.resume else _new_run(args)
    problem = problem_lib.prepare(cfg)  # demo and robot errors surface here, before any file exists
    memory.check_batch([cfg], seeds, max_batch)  # and a batch that cannot fit
    cluster.agree_configs([cfg], seeds, max_batch)  # every process of a job runs the same
    writer = cluster.is_writer()  # only process 0 of a job writes (and reports)
    if not args.resume and writer:  # the default name gets a suffix if another run took it
        out = rundir.create(out, cfg, overwrite=args.overwrite, unique=args.out is None)
        saved = config_lib.load_config(out / rundir.CONFIG)
        if cfg.robot.model != saved.robot.model and jax.process_count() == 1:  # every process alike
            cfg = saved  # a user's model copied into the run folder: the run (and a resume) use the copy
            problem = problem._replace(config=cfg)
    quiet = args.quiet or not writer
    say = _say(quiet)
    robot = robot_lib.spec(cfg.robot, cfg.base_dir)
    units = "/".join(sorted({robot.units()[i] for i in robot_lib.joint_indices(robot, cfg.task.joints)}))
    say(f"tsjax run: {summary.method_name(cfg)} on {cfg.robot} ({cfg.sim.backend}), "
        f"imitation RMSE {problem.lfd_rmse:.4g} {units} -> {out}")
    if note := problem_lib.demo_note(problem):  # a short demonstration was time-scaled
        say(note)
    if note := reach.check(cfg):  # a task-space via-point at the edge of the workspace
        print(f"tsjax: warning: {note}", file=sys.stderr)
    if cfg.sim.backend == "mjx" and robot.user:
        for line in robot_lib.describe_lines(robot_lib.describe(cfg)):
            say(line)
        pairs = mjx_sim.contact_pairs(robot_lib.build(cfg))
        kinds = ", ".join(f"{k} {n}" for k, n in pairs.items() if k != "total")
        say(f"contacts: {pairs['total']} geom pairs checked" + (f" ({kinds})" if kinds else ""))

    def write(results):  # before the final checkpoint: a failing save cannot lose them
        if writer:
            rundir.finish(out, results[0])

    try:
        result = runner.run(cfg, seeds=seeds, problem=problem, progress=say, checkpoint_dir=out / rundir.CHECKPOINTS,
                            resume=bool(args.resume), max_batch=max_batch, finish=write, abandon_compile=True)
    except runner.Interrupted as stop:
        print(_stopped_line(stop, out), file=sys.stderr)
        return EXIT_INTERRUPTED
    except checkpoint.SaveError as err:
        print(f"tsjax: error: {err}", file=sys.stderr)
        return EXIT_FAILED
    except OSError as err:  # writing the results (a full disk): each file is complete or absent
        print(f"tsjax: error: {err.filename or out}: not written ({err.strerror or err}); once there is room: "
              f"tsjax run --resume {shlex.quote(str(out))}", file=sys.stderr)
        return EXIT_FAILED
    if writer:
        _plots(out, say)
    s = result.summary
    if args.json and writer:
        print(json.dumps(rundir.jsonable(s)))
    elif not quiet:
        print(f"{s['method']}: final cost {s['final_cost']:.4g} (imitated {s['initial_cost']:.4g}), "
              f"compile {s['compile_time_s']:.1f} s, run {s['run_time_s']:.2f} s -> {out}")
    for warning in playback.saturation_warnings(s):
        print(f"tsjax: warning: {warning}", file=sys.stderr)
    failure = summary.status_line(cfg, s)  # results are written; the exit code says they failed
    if failure:
        print(f"tsjax: {failure}", file=sys.stderr)
        return EXIT_FAILED
    return 0


def _new_run(args):
    """(config, seeds, max batch, output folder to make) of ``tsjax run CONFIG``; ConfigError on bad input."""
    from twospace_jax import rundir
    from twospace_jax import config as config_lib

    if not args.config:
        raise ConfigError("tsjax run: a CONFIG file (or --resume RUN_DIR) is required")
    seeds = 1 if args.seeds is None else args.seeds
    if seeds < 1:
        raise ConfigError(f"--seeds: expected a positive integer, got {seeds}")
    cfg = config_lib.load_config(args.config, args.overrides)
    out = Path(args.out) if args.out else rundir.default_out(Path(args.config).stem)
    rundir.check_writable(out, args.overwrite, unique=args.out is None)
    return cfg, seeds, _max_batch(args.max_batch), out


def _resumed(args):
    """(config, seeds, max batch, folder) of ``tsjax run --resume RUN_DIR``, as the run started;
    ConfigError for anything that would change it or a folder with nothing to resume."""
    from twospace_jax import checkpoint, rundir
    from twospace_jax import config as config_lib

    out = Path(args.resume)
    if args.config or args.overrides or args.out or args.overwrite:
        raise ConfigError("--resume RUN_DIR takes no CONFIG, --set, --out or --overwrite: the run directory has them")
    if not rundir.is_run(out):
        raise ConfigError(f"--resume {out}: not a run directory (no {rundir.CONFIG})")
    cfg = config_lib.load_config(out / rundir.CONFIG)
    meta = checkpoint.read_meta(out / rundir.CHECKPOINTS)
    seeds = _as_started("--seeds", args.seeds, meta.get("seeds", 1), out)
    return cfg, seeds, _as_started("--max-batch", args.max_batch, meta.get("max_batch"), out), out


def _as_started(flag: str, given, started, out: Path):
    """A run resumes as it started: ``flag``'s value then, or ConfigError if ``given`` differs."""
    if given is not None and given != started:
        was = f"{flag} {started}" if started is not None else f"no {flag}"
        raise ConfigError(f"{flag} {given}: {out} was started with {was}; --resume continues it as it was "
                          f"(leave {flag} out)")
    return started


def _stopped_line(stop, out: Path, command: str = "run") -> str:
    """The one line of a run (or sweep) stopped by a signal: how far it got and the exact command to go on."""
    if stop.resumable:
        return f"tsjax: {stop}; resume with: tsjax {command} --resume {shlex.quote(str(out))}"
    return f"tsjax: interrupted before its first compiled call completed: nothing to resume in {out}; " \
           "start again with --overwrite"


def _plots(out: Path, say) -> None:
    """Draw a finished run's plots. The results are written by then, so a failure loses nothing:
    it becomes one line (where the results are, how to retry) and exit code EXIT_FAILED."""
    from twospace_jax import plots

    say("writing plots ...")
    try:
        paths = plots.write_all(out)
    except Exception as err:  # noqa: BLE001 - whatever broke the drawing, the run itself is done
        reason = str(err) if isinstance(err, ConfigError) else f"{type(err).__name__}: {err}"
        raise _AfterRunError(f"{reason}; the run's results are in {out} (tsjax plot {out} draws them again)")
    say(f"plots: {', '.join(p.name for p in paths)}")


def cmd_sweep(args) -> int:
    from twospace_jax import study

    given = [flag for flag, value in (("CONFIG", args.config), ("--grid", args.grid or None),
                                      ("--set", args.overrides or None), ("--seeds", args.seeds),
                                      ("--out", args.out), ("--overwrite", args.overwrite or None))
             if value is not None]
    if args.resume and given:
        raise ConfigError(f"--resume {args.resume}: takes no {given[0]} (the sweep folder has its config, "
                          "grid and seeds)")
    if not args.resume and not args.config:
        raise ConfigError("tsjax sweep: a CONFIG file (or --resume SWEEP_DIR) is required")
    setup_jax()
    from twospace_jax import cluster, runner

    try:
        target, result = study.sweep_main(args.config, args.grid, args.overrides, args.seeds, args.out,
                                          args.overwrite, _max_batch(args.max_batch),
                                          _say(args.quiet or not cluster.is_writer()),
                                          resume_dir=args.resume)
    except runner.Interrupted as stop:
        print(_stopped_line(stop, stop.folder, "sweep"), file=sys.stderr)
        return EXIT_INTERRUPTED
    failed = study.failed_settings(result)
    if not cluster.is_writer():  # process 0 of a job reports
        return EXIT_FAILED if failed and len(failed) == len(result.settings) else 0
    for line in study.report(target, result):
        print(line)
    if not failed:
        return 0
    # Results are written either way; a sweep with nothing finite is a failure, a partly failed
    # one (too much noise at one end of a grid) is a result, with one line saying where.
    n = len(result.settings)
    print(f"tsjax: {len(failed)}/{n} setting(s) failed or diverged ({target}/settings/NNN/summary.json: "
          f"'status'; first: {result.settings[failed[0]].label()})", file=sys.stderr)
    return EXIT_FAILED if len(failed) == n else 0


def cmd_plot(args) -> int:
    from twospace_jax import plots

    for path in plots.main(args.run_dir):
        print(path)
    return 0


def cmd_render(args) -> int:
    from twospace_jax import render

    try:
        print(render.main(args.run_dir, args.out, args.seed, args.fps))
    except render.RenderError as err:
        print(f"tsjax: error: {err}", file=sys.stderr)
        return EXIT_FAILED
    return 0


def cmd_eval(args) -> int:
    from twospace_jax import replay

    say = _say(args.quiet)
    out, summary = replay.main(args.run_dir, args.overrides, args.out, say)
    _plots(out, say)
    print(f"final cost {summary['final_cost']:.4g} (imitated {summary['initial_cost']:.4g}) -> {out}")
    if summary["status"] != "ok":  # results are written; the exit code says they are not finite
        print(f"tsjax: the replayed policy's cost is not finite ({out}/summary.json: 'status')", file=sys.stderr)
        return EXIT_FAILED
    return 0


def cmd_export(args) -> int:
    from twospace_jax import export

    for path in export.main(args.run_dir, args.out, args.format, args.rate):
        print(path)
    return 0


def cmd_info(args) -> int:
    import jax

    from twospace_jax import summary

    print(f"devices: {', '.join(str(d) for d in jax.devices())}")
    print(f"default backend: {jax.default_backend()}")
    for name, version in summary.versions().items():
        print(f"{name}: {version}")
    print(f"compilation cache: {_cache_dir()}")
    return 0


def _check_gl(command: str) -> None:
    """Before anything imports mujoco (which raises on a MUJOCO_GL it does not know): ``render``
    refuses an invalid MUJOCO_GL naming the valid values; other commands draw nothing and drop it."""
    if command == "render":
        gl_backend.backend()
    else:
        gl_backend.drop_invalid()


def _error(message: str, code: int) -> int:
    _end_bar()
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
        commands = {"run": cmd_run, "sweep": cmd_sweep, "plot": cmd_plot, "render": cmd_render, "eval": cmd_eval,
                    "export": cmd_export, "info": cmd_info}
        return commands[args.command](args)
    except ConfigError as err:
        return _error(f"error: {err}", EXIT_BAD_INPUT)
    except _AfterRunError as err:
        return _error(f"error: {err}", EXIT_FAILED)
    except KeyboardInterrupt:
        return _error("interrupted", EXIT_INTERRUPTED)
    finally:
        _end_bar()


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
