"""What each ``tsjax`` command does, once :mod:`.cli` has parsed it and checked the environment.

Host code: load the config, call the library, write the run folder, report. Every error a user
can mend is a ``ConfigError`` (exit 2, one line, nothing written); a step after the results were
written that fails is an ``AfterRunError`` (exit 3). :data:`COMMANDS` maps a command's name to
its function.
"""

import contextlib
import json
import os
import shlex
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from twospace_jax import checkpoint, cluster
from twospace_jax import config as config_lib
from twospace_jax import contacts as contacts_lib
from twospace_jax import exploration, export, footprint, interrupt, lock, methods, playback
from twospace_jax import problem as problem_lib
from twospace_jax import programs, progress, reach, render, replay, robustness
from twospace_jax import robot as robot_lib
from twospace_jax import rundir, runner
from twospace_jax import sim as sim_lib
from twospace_jax import summary, sweepdir, sweeps
from twospace_jax.errors import EXIT_FAILED, EXIT_INTERRUPTED, AfterRunError, ConfigError, os_hint, os_reason
from twospace_jax.interrupt import Interrupted
from twospace_jax.sim import mjc
from twospace_jax.sim import mjx as mjx_sim


def _run_config(path, overrides):
    """The config of ``tsjax run PATH``; a sweep's config.yaml is refused with what to run instead."""
    try:
        return config_lib.load_config(path, overrides)
    except config_lib.SweepFile as err:
        raise ConfigError(sweepdir.run_hint(err)) from None


def _cache_dir() -> Path:
    return Path(os.environ.get("TSJAX_CACHE_DIR", Path.home() / ".cache" / "twospace_jax" / "xla"))


def setup_jax() -> None:
    """Multi-host start-up where a cluster set it up, and the persistent compilation cache, so a
    repeated run starts warm (DESIGN §5); before anything compiles (``tsjax run``: before prepare).

    Every program is cached, however fast it compiled: the ~170 eager operations of a SCARA run's
    host code (prepare, scoring) compile in ~25 ms each on the 2-core CPU and read back in ~2
    (benchmarks/startup.py: ~3 s of a warm run). The traced form of the two large programs is
    kept there too (:mod:`twospace_jax.programs`)."""
    cluster.initialize()
    jax.config.update("jax_compilation_cache_dir", str(_cache_dir()))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)


def _max_batch(value):
    if value is not None:
        config_lib.check_count("--max-batch", value)
    return value


def cmd_run(args) -> int:
    setup_jax()  # before any JAX computation (prepare's): a job of several processes starts here
    resumed = _resumed(args) if args.resume else None
    if isinstance(resumed, str):  # a finished run: nothing to do
        print(resumed)
        return 0
    cfg, seeds, max_batch, out = resumed or _new_run(args)
    problem = problem_lib.prepare(cfg)  # demo and robot errors surface here, before any file exists
    footprint.check_batch([cfg], seeds, max_batch)  # and a batch that cannot fit
    cluster.agree_configs([cfg], seeds, max_batch)  # every process of a job runs the same
    writer = cluster.is_writer()  # only process 0 of a job writes (and reports)
    unique = not args.resume and args.out is None  # a default name gets a suffix if another run took it
    with contextlib.ExitStack() as held:
        if writer and not unique:
            held.enter_context(lock.hold(out))  # one writer per folder, for the run's life
        folder = out  # where the run is written now: beside ``out`` until an --overwrite replaces it
        if not args.resume and writer:
            folder, local = rundir.create(out, cfg, overwrite=args.overwrite, unique=unique)
            out = folder if unique else out
            if jax.process_count() == 1:  # every process alike
                cfg = local  # the files it names copied into the run folder: the run (and a resume) use the copies
                # an --overwrite's staged folder becomes ``out`` at the first checkpoint, before the run reads them again
                problem = problem._replace(config=cfg if folder == out else rundir.rehomed(cfg, out))
            if unique:
                held.enter_context(lock.hold(out))
        try:
            return _learn(args, cfg, seeds, max_batch, problem, out, folder, writer)
        finally:
            if writer:
                rundir.discard(folder, out)  # an --overwrite stopped before its first checkpoint: the old run stays


def _learn(args, cfg, seeds, max_batch, problem, out: Path, folder: Path, writer: bool) -> int:
    """Run the learning into ``folder`` (``out``, or beside it until the first checkpoint moves it
    there) and report; the exit code."""
    quiet = args.quiet or not writer
    say = progress.printer(quiet)
    _describe_run(cfg, problem, out, say)
    for warning in filter(None, (_unit_switch(args, cfg), _too_wide(cfg, problem))):  # before compiling
        print(f"tsjax: warning: {warning}", file=sys.stderr)
    where = {"folder": folder}

    def moved() -> Path:  # after every save: the first puts an --overwrite's new run in the old one's place
        where["folder"] = rundir.replace(where["folder"], out)
        return out / rundir.CHECKPOINTS

    def write(results):  # before the final checkpoint: a failing save cannot lose them
        if writer:
            rundir.finish(where["folder"], results[0])

    try:
        result = runner.run(cfg, seeds=seeds, problem=problem, progress=say, checkpoint_dir=folder / rundir.CHECKPOINTS,
                            resume=bool(args.resume), max_batch=max_batch, finish=write, after_save=moved,
                            abandon_compile=True, live=not quiet and sys.stderr.isatty())
    except Interrupted as stop:
        progress.say_line(_stopped_line(stop, out, replacing=where["folder"] != out,
                                        again=_start_again(out, seeds, max_batch)))
        return EXIT_INTERRUPTED
    except checkpoint.SaveError as err:
        print(f"tsjax: error: {err}", file=sys.stderr)
        return EXIT_FAILED
    except OSError as err:  # writing the results (a full disk): each file is complete or absent
        print(f"tsjax: error: {err.filename or out}: not written ({os_reason(err)})"
              f"{os_hint(err, f'tsjax run --resume {shlex.quote(str(out))}')}", file=sys.stderr)
        return EXIT_FAILED
    if writer:
        _plots(out, say)
    s = result.summary
    if args.json and writer:
        print(json.dumps(rundir.jsonable(s)))
    elif not quiet:
        if gains := summary.refit_line(s):
            progress.say_line(gains, sys.stdout)
        progress.say_line(f"{s['method']}: final cost {s['final_cost']:.4g} ({_final_of(s)}; imitated "
                          f"{s['initial_cost']:.4g}), compile {s['compile_time_s']:.1f} s, run {s['run_time_s']:.2f} s "
                          f"-> {out}{summary.worse_note(s, out)}", sys.stdout)
    for warning in playback.warnings(s):
        print(f"tsjax: warning: {warning}", file=sys.stderr)
    failure = summary.status_line(cfg, s)  # results are written; the exit code says they failed
    if failure:
        print(f"tsjax: {failure}", file=sys.stderr)
        return EXIT_FAILED
    return 0


def _final_of(s: dict) -> str:
    """What the last line's final cost is: not the progress line's last figures (the mean policy
    before the last update, the best roll-out), but the policy after it, as summary.json has it."""
    if "seeds" in s:
        return f"the final mean policies' mean over {s['n_seeds']} seeds: summary.json's final_cost"
    return "the final mean policy's: summary.json's final_cost"


def _describe_run(cfg, problem, out: Path, say) -> None:
    """The run's first lines: method, robot, imitation error in the task joints' units, a time-scaled
    demonstration, a via-point at the edge of the workspace, and for a user's robot in MuJoCo (C or
    MJX) its joints' roles, physics step and the contact pairs kept."""
    robot = robot_lib.spec(cfg.robot, cfg.base_dir)
    units = "/".join(sorted({robot.units()[i] for i in robot_lib.joint_indices(robot, cfg.task.joints)}))
    say(f"tsjax run: {summary.method_name(cfg)} on {cfg.robot} ({problem_lib.backend_note(cfg)}), "
        f"imitation RMSE {problem.lfd_rmse:.4g} {units}, {problem_lib.noise_note(cfg)} -> {out}")
    if note := problem_lib.demo_note(problem):  # a short demonstration was time-scaled
        say(note)
    if cfg.randomize is not None:
        say(robustness.describe(cfg))
    if note := reach.check(cfg):  # a task-space via-point at the edge of the workspace
        print(f"tsjax: warning: {note}", file=sys.stderr)
    if sim_lib.physical(cfg.sim.backend) and robot.user:
        for line in robot_lib.describe_lines(robot_lib.describe(cfg)):
            say(line)
        host = sim_lib.get(problem.spec.task.sim.backend).host  # MuJoCo C: no MJX prices, the file's hulls
        model = robot_lib.build(cfg, mesh_hull=0 if host else None)
        pairs = mjx_sim.contact_pairs(model)
        kinds = ", ".join(f"{k} {n}" for k, n in pairs.items() if k != "total")
        choice = robot_lib.contact_choice(cfg)
        price = None if host or not pairs["total"] else mjx_sim.pair_price(model)
        cost = (f", priced {mjx_sim.format_us(price['pairs_us'])} a physics step and roll-out, "
                f"{mjx_sim.times(price['ratio'])} the pair-free step (2-core CPU)" if price else "")
        say(f"contacts: {pairs['total']} geom pairs checked" + (f" ({kinds})" if kinds else "") + cost
            + _dropped(choice))
        if not host:
            _describe_mjx(cfg, model, choice, say)


def _describe_mjx(cfg, model, choice: dict, say) -> None:
    """What only MJX's collisions have: capped mesh hulls, a dear pair, a pair MJX cannot collide."""
    if line := robot_lib.hull_line(model, cfg.sim.mesh_hull):
        say(line)
    if note := mjx_sim.cost_note(model):
        print(f"tsjax: warning: {note}", file=sys.stderr)
    for body in choice.get("not_collidable_in_mjx", ()):
        print(f"tsjax: warning: the environment's body {body} collides with nothing (sim.contacts: task): MJX "
              "has no collision function for that pair, and the robot cannot reach the body", file=sys.stderr)


def _too_wide(cfg, problem) -> str | None:
    """The warning for an exploration σ whose movement std (E2) is wider than a learned joint's range."""
    if methods.get(cfg.pi2.method).gradient:  # no exploration
        return None
    robot = robot_lib.spec(cfg.robot, cfg.base_dir)
    index = robot_lib.joint_indices(robot, cfg.task.joints)
    dtype = problem.weights.dtype
    std = programs.movement_std()(problem.spec.task.dmp, problem.basis, jnp.asarray(cfg.task.start, dtype),
                                  jnp.asarray(cfg.task.goal, dtype), cfg.pi2.noise, cfg.pi2.noise_units)
    return exploration.too_wide(cfg.pi2.noise, cfg.pi2.noise_units, np.asarray(std), cfg.task.joints,
                                [robot.ranges[i] for i in index], [robot.units()[i] for i in index])


def _unit_switch(args, cfg) -> str | None:
    """The warning for ``--set pi2.noise_units`` that gives the config file's ``pi2.noise``, written
    for the other unit, another meaning (None where ``pi2.noise`` is given too, or the unit is the file's)."""
    keys = {".".join(config_lib.parse_override(text)[0]) for text in args.overrides or ()}
    if not args.config or "pi2.noise_units" not in keys or "pi2.noise" in keys:
        return None
    written = config_lib.read_yaml(args.config).get("pi2")
    if not isinstance(written, dict) or written.get("noise") is None:
        return None
    units = cfg.pi2.noise_units
    was = written.get("noise_units") or ("weights" if cfg.robot.model in robot_lib.ROBOTS else "trajectory")
    if was == units:
        return None
    unit = {"weights": "weight", "trajectory": "trajectory"}
    meaning = "rad (m) of movement std at its peak" if units == "trajectory" else "a std in weight units"
    return (f"pi2.noise_units: {units} (--set) makes {args.config}'s pi2.noise: {written['noise']:g}, written for "
            f"{unit[was]} units, mean {written['noise']:g} {meaning}; give pi2.noise in {unit[units]} units too "
            f"(its default there: --set pi2.noise={config_lib.default_noise(cfg, units):g})")


def _dropped(choice: dict) -> str:
    """What ``sim.contacts: task`` dropped, for the run's contacts line."""
    if choice["mode"] != "task" or "dropped_body_pairs" not in choice:
        return f" (sim.contacts: {choice['mode']})"
    meshes = (f", and {choice['meshes_not_colliding']} robot meshes collide no more (their bodies have primitives)"
              if choice["meshes_not_colliding"] else "")
    return (f"; sim.contacts: task dropped what the task's envelope never brings within "
            f"{contacts_lib.MARGIN * 100:g} cm: {choice['geoms_not_colliding']} geoms collide no more and "
            f"{choice['dropped_body_pairs']} body pairs are excluded ({choice['kept_body_pairs']} kept){meshes}")


def _new_run(args):
    """(config, seeds, max batch, output folder to make) of ``tsjax run CONFIG``; ConfigError on bad input."""
    if not args.config:
        raise ConfigError("tsjax run: a CONFIG file (or --resume RUN_DIR) is required")
    seeds = 1 if args.seeds is None else args.seeds
    config_lib.check_count("--seeds", seeds)
    cfg = _run_config(args.config, args.overrides)
    out = Path(args.out) if args.out else rundir.default_out(Path(args.config).stem)
    rundir.check_writable(out, args.overwrite, unique=args.out is None)
    return cfg, seeds, _max_batch(args.max_batch), out


def _resumed(args):
    """(config, seeds, max batch, folder) of ``tsjax run --resume RUN_DIR``, as the run started,
    or for a run that has finished the line to print (it changes nothing); ConfigError for
    anything that would change it or a folder with nothing to resume."""
    out = Path(args.resume)
    if args.config or args.overrides or args.out or args.overwrite:
        raise ConfigError("--resume RUN_DIR takes no CONFIG, --set, --out or --overwrite: the run directory has them")
    if not rundir.is_run(out):
        raise ConfigError(f"--resume {out}: not a run directory (no {rundir.CONFIG})")
    finished = all((out / name).is_file() for name in (*rundir.REQUIRED, *rundir.RESULTS, rundir.POLICY))
    try:
        cfg = rundir.run_config(out)  # as the run held it: its files relative to the folder, which may have moved
    except config_lib.SweepFile as err:
        raise ConfigError(sweepdir.run_hint(err)) from None
    try:
        meta = checkpoint.read_meta(out / rundir.CHECKPOINTS)
    except ConfigError as err:
        if finished:  # its checkpoints are gone: nothing to check --seeds against, and nothing to do
            return _finished(out)
        if checkpoint.NO_CHECKPOINT in str(err):  # stopped before its first checkpoint: the command that works
            raise ConfigError(f"--resume {out}: holds no complete checkpoint, nothing to resume; "
                              f"{_start_again(out, args.seeds, args.max_batch)}") from None
        raise
    seeds = _as_started("--seeds", args.seeds, meta.get("seeds", 1), out)
    max_batch = _as_started("--max-batch", args.max_batch, meta.get("max_batch"), out)
    return _finished(out) if finished else (cfg, seeds, max_batch, out)


def _finished(out: Path) -> str:
    """The line for ``--resume`` of a run whose result files are all written."""
    try:
        final = f"final cost {float(rundir.read_json(out / rundir.SUMMARY)['final_cost']):.4g}; "
    except (ConfigError, KeyError, TypeError, ValueError):
        final = ""
    return f"tsjax run --resume {out}: already finished ({final}nothing to do; tsjax plot, eval or export read it)"


def _as_started(flag: str, given, started, out: Path):
    """A run resumes as it started: ``flag``'s value then, or ConfigError if ``given`` differs."""
    if given is not None and given != started:
        was = f"{flag} {started}" if started is not None else f"no {flag}"
        raise ConfigError(f"{flag} {given}: {out} was started with {was}; --resume continues it as it was "
                          f"(leave {flag} out)")
    return started


def _stopped_line(stop, out: Path, command: str = "run", replacing: bool = False,
                  again: str = "start again with --overwrite") -> str:
    """The one line of a run (or sweep) stopped by a signal: how far it got and the exact command
    to go on (``again``: where nothing can be resumed). ``replacing``: an --overwrite stopped
    before its first checkpoint, which keeps the old run."""
    if stop.resumable:
        return f"tsjax: {stop}; resume with: tsjax {command} --resume {shlex.quote(str(out))}"
    if replacing:
        return f"tsjax: interrupted before its first checkpoint: nothing saved; {out} is unchanged (the old one is kept)"
    if stop.at_once:
        return f"tsjax: {stop} in {out}; {again}"
    return f"tsjax: interrupted before its first compiled call completed: nothing to resume in {out}; {again}"


def _start_again(out: Path, seeds=None, max_batch=None) -> str:
    """The exact command that starts a run stopped before its first checkpoint again, in its own
    folder, from the config saved there (``tsjax resume`` has nothing to go on)."""
    flags = (f" --seeds {seeds}" if seeds not in (None, 1) else "") + (f" --max-batch {max_batch}" if max_batch else "")
    return (f"start again with: tsjax run {shlex.quote(str(out / rundir.CONFIG))} --out {shlex.quote(str(out))} "
            f"--overwrite{flags}")


def _plots(out: Path, say) -> None:
    """Draw a finished run's plots. The results are written by then, so a failure loses nothing:
    it becomes one line (where the results are, how to retry) and exit code EXIT_FAILED."""
    from twospace_jax import plots  # lazy: matplotlib loads (and caches fonts) only where figures are drawn

    say("writing plots ...")
    try:
        paths = plots.write_all(out)
    except Exception as err:  # noqa: BLE001 - whatever broke the drawing, the run itself is done
        reason = str(err) if isinstance(err, ConfigError) else f"{type(err).__name__}: {err}"
        raise AfterRunError(f"{reason}; the run's results are in {out} (tsjax plot {out} draws them again)")
    say(f"plots: {', '.join(p.name for p in paths)}")


def cmd_sweep(args) -> int:
    given = [flag for flag, value in (("CONFIG", args.config), ("--grid", args.grid or None),
                                      ("--set", args.overrides or None), ("--seeds", args.seeds),
                                      ("--out", args.out), ("--overwrite", args.overwrite or None))
             if value is not None]
    if args.resume and given:
        raise ConfigError(f"--resume {args.resume}: takes no {given[0]} (the sweep folder has its config, "
                          "grid and seeds)")
    if not args.resume and not args.config:
        raise ConfigError("tsjax sweep: a CONFIG file (or --resume SWEEP_DIR) is required")
    if args.resume and (Path(args.resume) / sweepdir.SUMMARY).is_file():
        print(f"tsjax sweep --resume {args.resume}: already finished (nothing to do; "
              f"{Path(args.resume) / sweepdir.SUMMARY} names the best setting)")
        return 0
    setup_jax()
    try:
        target, result = sweeps.sweep_main(args.config, args.grid, args.overrides, args.seeds, args.out,
                                          args.overwrite, _max_batch(args.max_batch),
                                          progress.printer(args.quiet or not cluster.is_writer()),
                                          resume_dir=args.resume)
    except Interrupted as stop:
        progress.say_line(_stopped_line(stop, stop.folder, "sweep", replacing=getattr(stop, "replacing", False)))
        return EXIT_INTERRUPTED
    failed = sweeps.failed_settings(result)
    if not cluster.is_writer():  # process 0 of a job reports
        return EXIT_FAILED if failed and len(failed) == len(result.settings) else 0
    for line in sweeps.report(target, result):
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
    from twospace_jax import plots  # lazy: matplotlib loads (and caches fonts) only where figures are drawn

    setup_jax()
    for path in plots.main(args.run_dir):
        print(path)
    return 0


def cmd_render(args) -> int:
    setup_jax()  # the robot's tracking program, compiled once across processes
    try:
        print(render.main(args.run_dir, args.out, args.seed, args.fps))
    except render.RenderError as err:
        print(f"tsjax: error: {err}", file=sys.stderr)
        return EXIT_FAILED
    return 0


EVAL_STOPPED = "interrupted: the eval wrote nothing (no folder is left); run it again"


def cmd_eval(args) -> int:
    say = progress.printer(args.quiet)
    with interrupt.stop_at_once(EVAL_STOPPED):  # as a run stops: one line, exit 130, nothing half-written
        try:
            setup_jax()  # the compilation cache and the program store: a repeated eval compiles nothing (issue 25)
            out, summary = replay.main(args.run_dir, args.overrides, args.out, say, args.randomize, args.tolerance,
                                       args.policy)
        except KeyboardInterrupt:  # replay.main removed the folder it was writing
            progress.say_line(f"tsjax: {EVAL_STOPPED}")
            return EXIT_INTERRUPTED
    _plots(out, say)
    print(f"final cost {summary['final_cost']:.4g} (imitated {summary['initial_cost']:.4g}) -> {out}")
    if "robustness" in summary:
        r = summary["robustness"]
        r = r if "seeds" not in r else r["seeds"][0]
        print(f"on {summary['robustness']['n_models']} drawn models: via error p50 {r['via_error']['p50']:.3g}, "
              f"p95 {r['via_error']['p95']:.3g}; within {summary['robustness']['tolerance']:g}: "
              f"{100 * r['within_tolerance']['via']:.1f} % (via), most sensitive {r['most_sensitive']}")
    if summary["status"] != "ok":  # results are written; the exit code says they are not finite
        print(f"tsjax: the replayed policy's cost is not finite ({out}/summary.json: 'status')", file=sys.stderr)
        return EXIT_FAILED
    return 0


def cmd_export(args) -> int:
    setup_jax()
    for path in export.main(args.run_dir, args.out, args.format, args.rate, args.policy):
        print(path)
    return 0


def cmd_info(args) -> int:
    print(f"devices: {', '.join(str(d) for d in jax.devices())}")
    print(f"default backend: {jax.default_backend()}")
    print(f"sim.backend auto: {sim_lib.why(sim_lib.AUTO)}; MuJoCo C threads: {mjc.n_threads()}")
    for name, version in summary.versions().items():
        print(f"{name}: {version}")
    print(f"compilation cache: {_cache_dir()}")
    return 0


COMMANDS = {"run": cmd_run, "resume": cmd_run, "sweep": cmd_sweep, "plot": cmd_plot, "render": cmd_render, "eval": cmd_eval,
            "export": cmd_export, "info": cmd_info}
