"""The user's path, timed: the presets as ``python -m estimator`` and ``experiments.run`` run them,
on simulated surveys, this checkout side by side with another tree (issue 19's targets).

    python -m benchmarks.user_path --vs OTHER_TREE --out DIR [--runs 5] [--quick]
                                   [--sections fits,simulate,run,sweep,scaling,results]
    python -m benchmarks.user_path --out DIR --render      # the report again, from DIR's JSON

Every figure is measured in fresh subprocesses, one per run, each with ``PYTHONPATH`` set to its
tree (this checkout, "this", or ``--vs``, "base"): the two run in turn, pair by pair (this, base;
base, this; ...) so that the ratio this/base is taken between neighbours when the machine's speed
drifts, and ``--runs`` pairs per figure (default 5). Each figure is the median of its runs, with the
min–max; each ratio the median of the pairs' ratios. The measuring end is
:mod:`benchmarks.user_path_child`, started by path (it imports nothing of this package). Sections:

- ``fits`` (a, b, f): the fits of ``paper``, ``matched``, ``full`` (end to end: variance passes and
  the 200-draw sampled covariance) and ``auto`` on the simulated ``paper`` survey (seed 7) and on
  ``typical`` (seed 0), multibeam off, read from a survey file each tree simulates itself (their
  digests are compared). In each process, the first fit (fresh) and the second (warm; not for
  ``auto``, the slowest, whose target is relative to ``full``'s), with the stage breakdown of
  :data:`benchmarks.user_path_child.STAGE_TITLES`, and the process's peak RSS;
- ``simulate`` (c): ``simulate_timed`` of ``paper`` seed 7 with and without its multibeam, per stage;
- ``run`` (d): the wall time of a whole ``python -m experiments.run`` of ``paper`` (start-up included);
- ``sweep`` (e, h): the README's quick sweep (``python -m experiments.sweep`` in an empty folder),
  wall time; its ``summary.md`` compared as text between the trees;
- ``scaling`` (g): ``full`` (with covariance) against n, the DVL rate raised to 20 Hz (n ≈ 50 000),
  this tree only (``--scaling-vs``: both): warm fit time and the fit's memory (peak RSS less the
  peak before the fit), with their log–log exponents;
- ``results`` (h): every preset on ``paper`` seeds 0–2 (and ``paper``, ``matched``, ``full`` on
  ``typical`` seed 0) in both trees:
  ``rms_warp_m`` and the largest differences of the soundings (m) and the covariance blocks
  (relative).

Writes ``DIR/user_path.md`` (the report, with PASS/FAIL against the targets) and
``DIR/user_path.json`` (every run). The synthetic scaling study stays in
:mod:`benchmarks.fit_scaling`. The full run takes ≈ 12–15 min on an idle 2-core machine, most of it
in the base tree's slow fits; ``--quick`` is a smoke run (paper only, 2 pairs, small sizes).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from benchmarks import user_path_report as report

ROOT = Path(__file__).resolve().parents[1]
CHILD = Path(__file__).resolve().with_name("user_path_child.py")
SECTIONS = ("fits", "simulate", "run", "sweep", "scaling", "results")
PRESETS = ("paper", "matched", "full", "baseline", "baseline-icp", "auto", "robust")
FIT_METHODS = ("paper", "matched", "full", "auto")
NO_MULTIBEAM = {"multibeam.enabled": False}


class Side:
    """One tree under test: its label, its root (the child's ``PYTHONPATH``) and its environment."""

    def __init__(self, label: str, root: Path) -> None:
        self.label, self.root = label, Path(root).resolve()
        self.env = {**os.environ, "PYTHONPATH": str(self.root)}

    def describe(self) -> dict:
        def git(*args):
            try:
                return subprocess.run(["git", "-C", str(self.root), *args], capture_output=True, text=True,
                                      timeout=30).stdout.strip()
            except (OSError, subprocess.SubprocessError):
                return ""
        return {"label": self.label, "root": str(self.root), "commit": git("rev-parse", "--short", "HEAD"),
                "dirty": bool(git("status", "--porcelain", "--untracked-files=no"))}


def run_process(side: Side, argv: list[str], cwd: Path, timeout: float) -> dict:
    """Run ``argv`` under ``side``'s environment; wall time, the child's own peak RSS (``wait4``),
    exit code and output. Killed (and reported as failed) after ``timeout`` seconds."""
    with tempfile.TemporaryFile() as out, tempfile.TemporaryFile() as err:
        start = time.perf_counter()
        proc = subprocess.Popen(argv, cwd=cwd, env=side.env, stdin=subprocess.DEVNULL, stdout=out,
                                stderr=err, start_new_session=True)
        deadline = start + timeout
        while True:
            pid, status, usage = os.wait4(proc.pid, os.WNOHANG)
            if pid:
                break
            if time.perf_counter() > deadline:
                os.killpg(proc.pid, 9)
                pid, status, usage = os.wait4(proc.pid, 0)
                break
            time.sleep(0.005)
        wall = time.perf_counter() - start
        proc.returncode = os.waitstatus_to_exitcode(status)
        out.seek(0)
        err.seek(0)
        return {"wall_s": wall, "peak_rss_mb": usage.ru_maxrss / 1024.0, "rc": proc.returncode,
                "stdout": out.read().decode(errors="replace"),
                "stderr": err.read().decode(errors="replace")[-3000:]}


def run_child(side: Side, mode: str, arguments: dict, timeout: float, cwd: Path) -> dict:
    """One child job; its JSON result under ``"result"`` (None if it failed: see ``"stderr"``)."""
    proc = run_process(side, [sys.executable, str(CHILD), mode, json.dumps(arguments)], cwd, timeout)
    proc["result"] = None
    for line in proc.pop("stdout").splitlines():
        if line.startswith("USER_PATH_RESULT "):
            proc["result"] = json.loads(line.removeprefix("USER_PATH_RESULT "))
    if proc["rc"] == 0:
        proc.pop("stderr")
    return proc


class Bench:
    def __init__(self, this: Side, base: Side, out: Path, runs: int, timeout: float, log) -> None:
        self.this, self.base, self.out, self.runs, self.timeout = this, base, out, runs, timeout
        self.log = log
        self.data: dict = {"sides": [this.describe(), base.describe()], "runs": runs}
        self.work = Path(tempfile.mkdtemp(prefix="user_path-"))

    def sides(self):
        return (self.this, self.base)

    def paired(self, name: str, job, runs: int | None = None) -> dict:
        """``runs`` pairs of ``job(side)`` (default ``self.runs``), alternating which side goes first."""
        results = {"this": [], "base": []}
        runs = runs or self.runs
        for i in range(runs):
            order = self.sides() if i % 2 == 0 else self.sides()[::-1]
            for side in order:
                results[side.label].append(job(side))
            self.log(f"  {name}: pair {i + 1}/{runs}")
        return results

    def tmp(self) -> Path:
        return Path(tempfile.mkdtemp(dir=self.work))

    # ---- sections --------------------------------------------------------------------------------
    def surveys(self, cases) -> dict:
        """Each side simulates each (scenario, seed, overrides) into its own survey file, once."""
        return {(side.label, scenario, seed, json.dumps(overrides)):
                self.survey(side, scenario, seed, overrides)
                for scenario, seed, overrides in cases for side in self.sides()}

    def fits(self, cases, methods) -> None:
        files = self.surveys([(s, seed, NO_MULTIBEAM) for s, seed in cases])
        out = self.data["fits"] = []
        for scenario, seed in cases:
            key = json.dumps(NO_MULTIBEAM)
            digests = {files[label, scenario, seed, key]["digest"] for label in ("this", "base")}
            same = len(digests) == 1
            for method in methods:
                fits = 1 if method == "auto" else 2     # auto, the slowest, fresh only: 15 min in all

                def job(side, scenario=scenario, seed=seed, method=method, fits=fits, key=key):
                    f = files[side.label, scenario, seed, key]
                    return run_child(side, "fit", {"survey": f["out"], "truth": f["truth"], "method": method,
                                                   "fits": fits}, self.timeout, self.work)
                self.log(f"fit {method} on {scenario} seed {seed}")
                out.append({"scenario": scenario, "seed": seed, "method": method, "fits": fits,
                            "surveys_identical": same, "runs": self.paired(method, job)})
                self.save()

    def simulate(self) -> None:
        out = self.data["simulate"] = []
        for multibeam in (False, True):
            overrides = {} if multibeam else NO_MULTIBEAM

            def job(side, overrides=overrides):
                return run_child(side, "simulate", {"scenario": "paper", "seed": 7, "overrides": overrides},
                                 self.timeout, self.work)
            self.log(f"simulate paper seed 7, multibeam {'on' if multibeam else 'off'}")
            out.append({"multibeam": multibeam, "runs": self.paired("simulate", job)})
            self.save()

    def run(self) -> None:
        argv = [sys.executable, "-m", "experiments.run", "--scenario", "paper", "--seed", "7", "--method",
                "paper", "--json", "--set", "multibeam.enabled=false"]

        def job(side):
            proc = run_process(side, argv, self.tmp(), self.timeout)
            try:
                row = json.loads(proc["stdout"])
                proc["row"] = {k: row.get(k) for k in ("status", "fit_seconds", "simulate_seconds",
                                                       "rms_warp_m")}
            except ValueError:
                proc["row"] = None
            proc.pop("stdout")
            return proc
        self.log("experiments.run paper seed 7")
        self.data["run"] = {"argv": argv[1:], "runs": self.paired("experiments.run", job)}
        self.save()

    def sweep(self, runs: int | None = None) -> None:
        argv = [sys.executable, "-m", "experiments.sweep"]
        tables = {}

        def job(side):
            folder = self.tmp()
            proc = run_process(side, argv, folder, max(self.timeout, 900))
            proc.pop("stdout")
            summary = folder / "sweep-out" / "summary.md"
            if side.label not in tables and summary.is_file():
                tables[side.label] = summary.read_text(encoding="utf-8")
            return proc
        self.log("quick sweep")
        self.data["sweep"] = {"runs": self.paired("quick sweep", job, runs), "tables": tables}
        self.save()

    def scaling(self, rates, both: bool) -> None:
        out = self.data["scaling"] = []
        sides = self.sides() if both else (self.this,)
        for rate in rates:
            overrides = {**NO_MULTIBEAM, "dvl.rate_hz": rate}
            for side in sides:
                f = self.survey(side, "paper", 7, overrides)
                self.log(f"scaling: full at dvl.rate_hz={rate} ({f['n_dvl']} pings), {side.label}")
                runs = [run_child(side, "fit", {"survey": f["out"], "method": "full", "fits": 2},
                                  self.timeout, self.work)
                        for _ in range(self.runs)]
                out.append({"side": side.label, "rate_hz": rate, "n_dvl": f["n_dvl"], "runs": runs})
                self.save()

    def survey(self, side: Side, scenario: str, seed: int, overrides: dict) -> dict:
        tag = hashlib.sha256(json.dumps(overrides, sort_keys=True).encode()).hexdigest()[:8]
        stem = self.work / f"{side.label}-{scenario}-{seed}-{tag}"
        args = {"scenario": scenario, "seed": seed, "overrides": overrides, "out": f"{stem}.nc",
                "truth": f"{stem}.truth.nc"}
        if (stem.parent / f"{stem.name}.json").is_file():
            return json.loads((stem.parent / f"{stem.name}.json").read_text(encoding="utf-8"))
        proc = run_child(side, "survey", args, self.timeout, self.work)
        if proc["result"] is None:
            raise SystemExit(f"{side.label}: simulating {scenario} seed {seed} {overrides} failed:\n"
                             f"{proc.get('stderr')}")
        made = {**args, **proc["result"]}
        (stem.parent / f"{stem.name}.json").write_text(json.dumps(made), encoding="utf-8")
        return made

    def results(self, cases) -> None:
        out = self.data["results"] = []
        for scenario, seed, methods in cases:
            entry = {"scenario": scenario, "seed": seed, "methods": list(methods)}
            for side in self.sides():
                npz = self.work / f"results-{side.label}-{scenario}-{seed}.npz"
                self.log(f"results: {scenario} seed {seed}, {side.label}")
                job = {"scenario": scenario, "seed": seed, "methods": list(methods), "npz": str(npz)}
                proc = run_child(side, "results", job, max(self.timeout, 1800), self.work)
                entry[side.label] = {"npz": str(npz), "proc": proc}
            entry["compare"] = report.compare_results(entry)
            out.append(entry)
            self.save()

    def save(self) -> None:
        (self.out / "user_path.json").write_text(json.dumps(self.data, indent=1, default=str) + "\n",
                                                 encoding="utf-8")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.user_path",
                                     description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--vs", help="the other tree (a worktree of this repository)")
    parser.add_argument("--out", required=True, help="output folder (created if missing)")
    parser.add_argument("--runs", type=int, default=None, help="pairs per figure (default 5; --quick: 2)")
    parser.add_argument("--quick", action="store_true", help="smoke run: paper only, small sizes, 2 pairs")
    parser.add_argument("--sections", default=",".join(SECTIONS),
                        help=f"comma-separated, run in that order, of {','.join(SECTIONS)} (default: all)")
    parser.add_argument("--scaling-vs", action="store_true", help="run the scaling section in both trees")
    parser.add_argument("--timeout", type=float, default=600.0, help="seconds per subprocess (default 600)")
    parser.add_argument("--render", action="store_true",
                        help="only write the report again from DIR/user_path.json (no runs)")
    args = parser.parse_args(argv)
    out = Path(args.out)
    if args.render:
        text = report.render(json.loads((out / "user_path.json").read_text(encoding="utf-8")))
        (out / "user_path.md").write_text(text, encoding="utf-8")
        print(text)
        return 0
    if args.vs is None:
        parser.error("--vs is required (the tree to compare against)")
    sections = [s.strip() for s in args.sections.split(",") if s.strip()]
    unknown = sorted(set(sections) - set(SECTIONS))
    if unknown:
        parser.error(f"--sections: unknown {unknown}; choose from {list(SECTIONS)}")
    runs = args.runs or (2 if args.quick else 5)
    if runs < 1:
        parser.error(f"--runs = {runs}: must be >= 1")
    base_root = Path(args.vs)
    if not (base_root / "estimator").is_dir():
        parser.error(f"--vs {args.vs}: no estimator/ there (not a tree of this repository)")
    out.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()

    def log(text: str) -> None:
        print(f"[{time.perf_counter() - started:7.1f} s] {text}", file=sys.stderr, flush=True)

    bench = Bench(Side("this", ROOT), Side("base", base_root), out, runs, args.timeout, log)
    bench.data.update({"quick": args.quick, "sections": sections, "load_before": os.getloadavg(),
                       "date_utc": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())})
    jobs = {
        "fits": lambda: bench.fits([("paper", 7)] if args.quick else [("paper", 7), ("typical", 0)],
                                   ("paper", "full") if args.quick else FIT_METHODS),
        "simulate": bench.simulate,
        "run": bench.run,
        "sweep": lambda: bench.sweep(1 if args.quick else None),
        "scaling": lambda: bench.scaling((2.5, 5.0) if args.quick else (2.5, 5.0, 10.0, 20.0),
                                         args.scaling_vs),
        "results": lambda: bench.results(
            [("paper", 0, ("paper", "matched"))] if args.quick else
            [*(("paper", seed, PRESETS) for seed in (0, 1, 2)), ("typical", 0, FIT_METHODS[:3])]),
    }
    for section in sections:          # in the order given
        jobs[section]()
    bench.data["load_after"] = os.getloadavg()
    bench.data["total_s"] = time.perf_counter() - started
    bench.save()
    shutil.rmtree(bench.work, ignore_errors=True)      # the survey files and the results' arrays
    text = report.render(bench.data)
    (out / "user_path.md").write_text(text, encoding="utf-8")
    print(text)
    log(f"wrote {out / 'user_path.md'} and {out / 'user_path.json'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
