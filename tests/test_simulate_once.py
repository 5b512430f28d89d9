"""Simulate once: the runs of one survey (methods and fit settings of one scenario, overrides and
seed) share one simulation, in this process and on Dask (``sweep_exec.run_all(...,
surveys=SharedSurveys)``; :func:`experiments.run.survey_key`, :func:`experiments.run.simulated`).

The simulator is replaced by a counter here (the runs' results do not matter, how often a survey
is simulated does); tests/test_cluster.py checks real sweeps on Dask against ``--workers 0``.
"""

import logging

import pytest

import icesim
from experiments import run as run_module
from experiments import sweep_exec
from experiments.run import SharedSurveys, simulated, survey_key

CALLS: list[tuple[str, int]] = []   # every simulation, by (scenario TOML, seed)


def fake_simulate(scenario, seed):
    CALLS.append((scenario.to_toml(), seed))
    if seed == 13:
        raise ValueError("the simulator failed on seed 13")
    return f"survey {seed}", f"truth {seed}"


@pytest.fixture
def counted(monkeypatch):
    """The simulator replaced by a counter (seed 13 fails, as a simulation can); an empty cache."""
    CALLS.clear()
    monkeypatch.setattr(icesim, "simulate", fake_simulate)
    monkeypatch.setattr(run_module, "_surveys", type(run_module._surveys)())
    return CALLS


def fake_run(spec):
    """A run that simulates as run_one does; says whether it had to simulate its survey itself."""
    before = len(CALLS)
    try:
        survey, _ = simulated(survey_key(spec))
    except ValueError as exc:
        return {"status": "error", "error": str(exc)}
    return {"status": "ok", "survey": survey, "simulated_here": len(CALLS) > before}


def tasks(seeds, methods=("paper", "baseline", "matched")):
    """Runs in a sweep's grid order: method by method, the seeds inside (surveys interleaved)."""
    return [(f"{m}-{s}", {"scenario": "small", "method": m, "seed": s}) for m in methods for s in seeds]


def test_the_survey_key_names_what_is_simulated():
    paper = survey_key({"scenario": "small", "method": "paper", "seed": 3})
    assert paper == survey_key({"scenario": "small", "method": "baseline", "seed": 3,
                                "method_overrides": {"position_elements": 2}})
    assert paper != survey_key({"scenario": "small", "method": "paper", "seed": 4})
    assert paper[1] == 3 and "enabled = false" in paper[0]       # DVL-only: the multibeam is off
    maps = survey_key({"scenario": "small", "method": "paper", "seed": 3, "maps": True})
    assert maps != paper and maps[1] == 3                      # the 3-D metrics need the multibeam
    assert survey_key({"survey": "x.nc", "method": "paper"}) is None
    assert survey_key({"scenario": "no-such-preset", "seed": 0}) is None   # the run fails by itself


def test_in_this_process_each_survey_is_simulated_once(counted, monkeypatch):
    monkeypatch.setattr(run_module, "SURVEY_CACHE_SIZE", 1)  # grid order would simulate every run
    rows = {}
    sweep_exec.run_all(tasks([0, 1]), lambda key, row, wall: rows.setdefault(key, row), run_fn=fake_run,
                       workers=0, surveys=SharedSurveys)
    assert sorted(seed for _, seed in counted) == [0, 1]
    expected = {f"{m}-{s}": f"survey {s}" for m in ("paper", "baseline", "matched") for s in (0, 1)}
    assert {key: row["survey"] for key, row in rows.items()} == expected
    counted.clear()
    sweep_exec.run_all(tasks([0, 1]), lambda *a: None, run_fn=fake_run, workers=0)   # not shared
    assert len(counted) == 6                                  # the check can fail


def test_on_dask_each_survey_is_one_task_that_its_runs_wait_for(counted):
    distributed = pytest.importorskip("distributed")
    rows = {}
    # workers in this process (threads), so that they see the counting simulator
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None,
                                  silence_logs=logging.ERROR) as cluster:
        sweep_exec.run_all(tasks([0, 1, 13, 2]), lambda key, row, wall: rows.setdefault(key, row),
                           run_fn=fake_run, scheduler=cluster.scheduler_address, surveys=SharedSurveys)
    assert len(rows) == 12
    ok = {key: row for key, row in rows.items() if not key.endswith("-13")}
    assert all(row["status"] == "ok" and not row["simulated_here"] for row in ok.values()), ok
    assert sorted(seed for _, seed in counted if seed != 13) == [0, 1, 2]
    # a simulation that fails is each run's own failed result, not a lost run
    failed = [row for key, row in rows.items() if key.endswith("-13")]
    assert [row["status"] for row in failed] == ["error"] * 3
    assert all("failed on seed 13" in row["error"] for row in failed)


def test_tasks_are_taken_survey_by_survey():
    todo = tasks([0, 1])
    groups = sweep_exec.survey_groups(todo, SharedSurveys)
    ordered = [key for key, _ in sweep_exec.by_survey(todo, groups)]
    assert ordered == ["paper-0", "baseline-0", "matched-0", "paper-1", "baseline-1", "matched-1"]
    alone = [("file", {"survey": "x.nc", "method": "paper"}), *todo[:2]]
    groups = sweep_exec.survey_groups(alone, SharedSurveys)
    assert [key for key, _ in sweep_exec.by_survey(alone, groups)] == ["file", "paper-0", "paper-1"]
