"""Running a sweep's points through submitit: side by side here, or as a Slurm job array.

Each point is one job: ``fibrelammps run CONFIG --out RUN_DIR --quiet``, under
``mpirun -n RANKS`` when a point gets several MPI ranks. That command itself skips a complete
run and continues an interrupted one from its checkpoint, so a job that is resubmitted after
a crash, a time limit or a pre-emption picks up where the run stopped.
"""

from __future__ import annotations

import math
import os
import shlex
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from .config import ConfigError


def default_mpi_launcher() -> str:
    """The mpirun beside this Python (the mpich wheel's), else the one on PATH."""
    exe = Path(sys.executable).with_name("mpirun")
    return str(exe) if exe.exists() else "mpirun"


def point_command(config: Path, run_dir: Path, ranks: int = 1, launcher: str | None = None) -> list[str]:
    """The command line that runs one point."""
    cmd = [sys.executable, "-m", "fibrelammps.cli", "run", str(config), "--out", str(run_dir), "--quiet"]
    if ranks > 1:
        cmd = [*shlex.split(launcher or default_mpi_launcher()), "-n", str(ranks), *cmd]
    return cmd


@dataclass
class PointJob:
    """A submitit job: run ``argv`` with its output appended to ``log``; returns the exit status.

    A picklable object rather than a closure, so that the job process (a new Python on this
    machine or on a cluster node) imports it from fibrelammps.
    """

    argv: list
    log: str
    run_dir: str = ""  # the point's run directory (whose lock names the job to signal)

    def __call__(self) -> int:
        Path(self.log).parent.mkdir(parents=True, exist_ok=True)
        with open(self.log, "a") as fh:
            fh.write(f"$ {shlex.join(self.argv)}\n")
            fh.flush()
            # one thread per rank: the points side by side share the cores
            return subprocess.call(self.argv, stdout=fh, stderr=subprocess.STDOUT,
                                   env={**os.environ, "OMP_NUM_THREADS": "1"})


def make_jobs(todo: list, configs: dict, root: Path, ranks: int, launcher: str | None) -> list[PointJob]:
    return [PointJob(point_command(configs[p.name], p.run_dir, ranks, launcher), str(root / "logs" / f"{p.name}.log"),
                     str(p.run_dir)) for p in todo]


class SweepStopped(Exception):
    """The local sweep was asked to stop (SIGTERM): its running points checkpointed and stopped."""

    def __init__(self, signum: int):
        super().__init__(f"stopped by signal {signum}")
        self.signum = signum


def _pid_file(root: Path) -> Path:
    return Path(root) / ".sweep.pid"


def sweep_process(root: Path) -> int | None:
    """The pid of a local sweep running in ``root`` on this host (None when there is none)."""
    from .lock import live_local_pid

    return live_local_pid(_pid_file(root))


def run_local(jobs: list[PointJob], root: Path, parallel: int, timeout_min: float, say=print) -> list[int]:
    """Run the jobs with submitit's local executor, ``parallel`` at a time; their exit statuses.

    SIGTERM to the sweep (``.sweep.pid`` in ``root`` names it) starts no further point and
    passes the signal on, once, to each running point, which writes its checkpoint and stops;
    then :class:`SweepStopped` is raised. (Ctrl-C reaches the points from the terminal itself.)
    """
    import signal
    import socket
    import threading

    import submitit

    from .lock import signal_holder

    ex = submitit.LocalExecutor(folder=root / "submitit")
    ex.update_parameters(timeout_min=timeout_min)
    status: list[int | None] = [None] * len(jobs)
    waiting = list(range(len(jobs)))
    running: dict = {}
    caught: list[int] = []
    main = threading.current_thread() is threading.main_thread()
    old = signal.signal(signal.SIGTERM, lambda signum, frame: caught.append(signum)) if main else None
    pid_file = _pid_file(root)
    pid_file.write_text(f"{socket.gethostname()} {os.getpid()}\n")
    forwarded: set = set()
    try:
        while waiting or running:
            if caught:
                waiting = []
                for i in running:
                    if i not in forwarded and jobs[i].run_dir:
                        # the point may not hold its lock yet (starting): try again next pass
                        if signal_holder(Path(jobs[i].run_dir), signal.SIGTERM):
                            forwarded.add(i)
            while waiting and len(running) < parallel:
                i = waiting.pop(0)
                running[i] = ex.submit(jobs[i])
            time.sleep(0.05)
            for i, job in list(running.items()):
                if job.done():
                    try:
                        status[i] = int(job.result())
                    except Exception as exc:  # the job process itself died (killed, timed out)
                        say(f"job {i}: {type(exc).__name__}: "
                            f"{str(exc).strip().splitlines()[-1] if str(exc).strip() else ''}")
                        status[i] = -1
                    del running[i]
                    say(f"  {Path(jobs[i].log).stem}: exit {status[i]}")
    finally:
        pid_file.unlink(missing_ok=True)
        if main:
            signal.signal(signal.SIGTERM, old)
    if caught:
        raise SweepStopped(caught[0])
    return status


def slurm_parameters(n: int, ranks: int, parallel: int, timeout_min: float, partition: str | None,
                     account: str | None, mem_gb: float | None, name: str) -> dict:
    """submitit SlurmExecutor parameters for an array of ``n`` points of ``ranks`` ranks each.

    One rank: the job is one task, run through srun as submitit does. Several: the allocation
    has ``ranks`` tasks on one node and the batch script starts mpirun itself (no srun around
    it, which would take the tasks mpirun needs).
    """
    p = {"job_name": name, "time": max(1, int(math.ceil(timeout_min))), "nodes": 1, "ntasks_per_node": ranks,
         "cpus_per_task": 1, "array_parallelism": parallel, "use_srun": ranks == 1,
         "setup": ["export OMP_NUM_THREADS=1"]}
    if partition:
        p["partition"] = partition
    if account:
        p["account"] = account
    if mem_gb:
        p["mem"] = f"{int(math.ceil(mem_gb))}GB"
    return p


def slurm_script(params: dict, folder: Path, n: int) -> str:
    """The sbatch text submitit writes for an array of ``n`` jobs with ``params`` (not submitted)."""
    # submitit's own sbatch writer (what SlurmExecutor submits), which needs no srun here
    from submitit.slurm.slurm import _make_sbatch_string

    command = " ".join([shlex.quote(sys.executable), "-u -m submitit.core._submit", shlex.quote(str(folder))])
    return _make_sbatch_string(command=command, folder=folder, map_count=n, **params)


def submit_slurm(jobs: list[PointJob], folder: Path, params: dict):
    """Submit the jobs as one Slurm job array; the submitit jobs."""
    import submitit

    try:
        ex = submitit.SlurmExecutor(folder=folder)
    except RuntimeError as exc:
        raise ConfigError(f"--executor slurm: {exc} (use --dry-run to write the job script only)") from None
    ex.update_parameters(**params)
    return ex.submit_array(jobs)



def default_jobs(executor: str, ranks: int) -> int:
    """Points side by side by default: here, as many as the cores hold at one rank per core
    (more only share the cores and slow each other down); on Slurm, 2 array tasks at a time."""
    if executor != "local":
        return 2
    return max(1, (os.cpu_count() or 1) // max(1, ranks))


def parse_points(text: str | None) -> list[str] | None:
    """``--points a,b``: the labels named (None: every point)."""
    if text is None:
        return None
    labels = [t.strip() for t in text.split(",") if t.strip()]
    if not labels:
        raise ConfigError(f"--points {text!r}: expected point labels, comma-separated")
    return labels


def sweep_root(sweep_file: str | Path, out: str | Path | None = None) -> Path:
    """The sweep directory: ``out``, else ``runs/sweeps/<file stem>``."""
    return (Path(out) if out else Path("runs") / "sweeps" / Path(sweep_file).stem).absolute()


def print_status(sweep_file: str | Path, out: str | Path | None = None, sets: dict | None = None, say=print) -> int:
    """``fibrelammps sweep FILE --status``: where each run stands, and the wall time left; runs nothing."""
    from . import sweep as sw
    from .sweep_status import run_rows, status_table

    root = sweep_root(sweep_file, out)
    say(status_table(run_rows(sw.load(sweep_file, sets), root), f"{Path(sweep_file).name} in {root}"))
    return 0


def execute(sweep_file: str | Path, out: str | Path | None = None, executor: str = "local", jobs: int | None = None,
            ranks: int = 1, time_limit: str = "24 h", partition: str | None = None, account: str | None = None,
            mem_gb: float | None = None, launcher: str | None = None, collect_only: bool = False,
            dry_run: bool = False, sets: dict | None = None, replicates: int | None = None,
            points: list[str] | None = None, say=print) -> int:
    """``fibrelammps sweep``: run the points that are not complete, then write the tidy table.

    ``replicates``: run only the first N replicates of every point (the others stay pending and
    do not count as failed); None runs all that the sweep file lists. ``points``: run only the
    points of these labels (the others stay pending, as above); None runs every point.

    Returns the exit status: 0 when every point is complete (or, with Slurm, submitted), 1 when
    some point failed.
    """
    from . import sweep as sw
    from .config import Field, _parse_quantity

    if jobs is None:
        jobs = default_jobs(executor, ranks)
    if jobs < 1:
        raise ConfigError(f"--jobs: expected a positive number of points side by side, got {jobs}")
    if ranks < 1:
        raise ConfigError(f"--ranks: expected a positive number of MPI ranks per point, got {ranks}")
    if replicates is not None and replicates < 1:
        raise ConfigError(f"--replicates: expected a positive number of replicates to run, got {replicates}")
    if executor not in ("local", "slurm"):
        raise ConfigError(f"--executor: expected 'local' or 'slurm', got {executor!r}")
    tq = _parse_quantity("--time", Field("quantity", "24 h", "", dim="s", positive=True), time_limit)
    timeout_min = float(tq.to("min").magnitude)
    sweep = sw.load(sweep_file, sets)
    root = sweep_root(sweep_file, out)
    labels = list(dict.fromkeys(p.label for p in sweep.points))
    unknown = [name for name in (points or []) if name not in labels]
    if unknown:
        raise ConfigError(f"--points: no point labelled {unknown[0]!r} in {Path(sweep_file).name}; "
                          f"its points are {', '.join(labels)}")
    sw.assign_run_dirs(sweep, root)
    root.mkdir(parents=True, exist_ok=True)

    def chosen(p) -> bool:
        return (replicates is None or p.replicate < replicates) and (not points or p.label in points)

    # the first replicate of every point before the second: a sweep stopped early (a session's
    # end, a wall-time limit) then holds every point once (sorted is stable: the file's order within)
    todo = sorted((p for p in sweep.points if chosen(p) and sw.status(p.run_dir) != "complete"),
                  key=lambda p: p.replicate)
    say(f"sweep {sweep.path.name}: {len(labels)} points x {sweep.replicates} replicates = {len(sweep.points)} runs in "
        f"{root}; {sum(sw.status(p.run_dir) == 'complete' for p in sweep.points)} complete, {len(todo)} to run"
        + (f" (replicates 0-{replicates - 1} only)" if replicates is not None and replicates < sweep.replicates else "")
        + (f" (points {', '.join(points)} only)" if points else ""))
    extra = {}
    if todo and not collect_only:
        configs = sw.write_configs(sweep, root)
        pjobs = make_jobs(todo, configs, root, ranks, launcher)
        if executor == "local" and dry_run:
            (root / "commands.txt").write_text("".join(f"{shlex.join(j.argv)}\n" for j in pjobs))
            say(f"dry run: the {len(pjobs)} point commands are in {root / 'commands.txt'}; nothing run")
            return 0
        if executor == "local":
            t0 = time.time()
            try:
                statuses = run_local(pjobs, root, jobs, timeout_min, say)
            except KeyboardInterrupt:
                # the runs got the same Ctrl-C and write their checkpoints; the same command continues
                sw.write_manifest(sweep, root)
                say(f"interrupted: run 'fibrelammps sweep {sweep_file}' again to continue")
                return 130
            except SweepStopped as exc:
                sw.write_manifest(sweep, root)
                say(f"{exc}: the running points wrote their checkpoints; run 'fibrelammps sweep {sweep_file}' "
                    f"again to continue")
                return 128 + exc.signum
            extra["last_invocation"] = {"executor": "local", "jobs": jobs, "ranks": ranks, "runs": len(pjobs),
                                        "wall_s": round(time.time() - t0, 3),
                                        "exit_statuses": dict(zip((p.name for p in todo), statuses))}
        else:
            params = slurm_parameters(len(pjobs), ranks, jobs, timeout_min, partition, account, mem_gb,
                                      f"fibrelammps-{Path(sweep_file).stem}")
            sdir = root / "slurm"
            sdir.mkdir(exist_ok=True)
            (sdir / "commands.txt").write_text("".join(f"{i}\t{shlex.join(j.argv)}\n" for i, j in enumerate(pjobs)))
            if dry_run:
                text = slurm_script(params, root / "submitit", len(pjobs))
                (sdir / "sweep.sbatch").write_text(text)
                say(f"dry run: the job script is {sdir / 'sweep.sbatch'} (array of {len(pjobs)}), the point "
                    f"commands (array index, command) {sdir / 'commands.txt'}; nothing submitted")
            else:
                sjobs = submit_slurm(pjobs, root / "submitit", params)
                job_id = sjobs[0].job_id.split("_")[0] if sjobs else None
                extra["slurm"] = {"array_job_id": job_id, "runs": len(pjobs), "submitted": sw.now_iso()}
                say(f"submitted Slurm array job {job_id} ({len(pjobs)} runs, {jobs} at a time); when it has "
                    f"finished: fibrelammps sweep {sweep_file} --collect")
        sw.write_manifest(sweep, root, extra)
        if executor == "slurm":
            return 0
    table = sw.collect(sweep, root)
    sw.write_manifest(sweep, root, extra)
    states = [sw.status(p.run_dir) for p in sweep.points]
    n_done = states.count("complete")
    say(f"table: {root / 'sweep.csv'} and sweep.parquet ({len(table)} rows, {n_done} of {len(states)} runs complete)")
    bad = [(p, s) for p, s in zip(sweep.points, states) if s != "complete" and chosen(p)]
    for p, s in bad[:10]:
        say(f"  {p.label} replicate {p.replicate}: {s} (log: {root / 'logs' / (p.name + '.log')})")
    return 0 if not bad or collect_only else 1
