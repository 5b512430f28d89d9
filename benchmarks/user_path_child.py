"""The measuring end of :mod:`benchmarks.user_path`: one fresh process, one job, one JSON line.

    python benchmarks/user_path_child.py MODE 'JSON ARGUMENTS'

It is started by path, with ``PYTHONPATH`` naming the tree under test (this checkout or another
worktree), so it imports nothing of its own package and only public names of ``icesim``,
``estimator`` and ``experiments`` by import statement. Modes:

- ``survey``: simulate (scenario, seed, overrides) and write the survey and its truth (the files
  the ``fit`` mode reads, as ``python -m estimator`` reads a survey);
- ``simulate``: time ``icesim.simulate.simulate_timed`` per stage (after the imports);
- ``fit``: read a survey, then fit it ``fits`` times in this process, as ``python -m estimator`` does
  (the heap pad first, when the tree has one): the first fit is the fresh-process one, the second
  the warm one. Each fit is broken down by stage (below), and the process's peak RSS is reported;
- ``results``: fit presets on simulated surveys as ``experiments.run.run_one`` does (multibeam only
  for pairs from the multibeam) and save every Estimate's soundings and covariance blocks (``.npz``)
  beside the metrics of ``experiments.metrics.evaluate``, for the two trees to be compared.

Stages. The stage functions of the fit are wrapped, in this process only, by ``perf_counter``
wrappers that add their *exclusive* time (their own time less that of the wrapped calls inside
them) to a stage; :data:`STAGE_FUNCTIONS` names them by module and attribute, as strings, so that a
function a tree lacks is skipped, and nothing of ``estimator`` is edited. Only modules that
importing ``estimator.fit`` has loaded are wrapped (importing one here would take its import out of
the fresh fit's time); the report lists what was wrapped. An outer search on a
problem without the loop pairs (A4) that its fit's config asks for, or one after a re-pairing that
changed the pairs, is a refinement fit: it counts to "pairs" rather than "outer". What no wrapper
covers (the robust inputs' annotation, the auto method's own selection when the tree calls the
wrapped functions through other names) is "other", or "auto" for ``estimator.auto.fit_auto``.
"""

from __future__ import annotations

import dataclasses
import hashlib
import importlib
import json
import resource
import sys
import time

STAGES = ("observations", "pairs", "outer", "covariance", "estimate", "auto", "other")
STAGE_TITLES = {
    "observations": "observations and screening",
    "pairs": "pairs and the refinement fits",
    "outer": "variance passes and the outer loop",
    "covariance": "covariance",
    "estimate": "the Estimate and the mapping",
    "auto": "auto's own selection",
    "other": "other (not wrapped)",
}
# (stage, module, attribute): the functions wrapped, each where the fit looks it up
STAGE_FUNCTIONS = (
    ("observations", "estimator.robust_inputs", "prepare_survey"),
    ("observations", "estimator.fit", "build_observations"),
    ("observations", "estimator.fit_memo", "build_observations"),   # once per fit, shared by its passes
    ("observations", "estimator.fit", "row_weights"),
    ("observations", "estimator.fit", "prepare"),  # its rest: bases, the inner problem
    ("pairs", "estimator.fit", "find_pairs"),
    ("pairs", "estimator.fit_memo", "find_pairs"),
    ("pairs", "estimator.fit", "_repair"),
    ("outer", "estimator.fit", "outer_search"),
    ("outer", "estimator.fit", "_fit"),  # its rest: the final evaluate, …
    ("outer", "estimator.fit", "_fit_variance_components"),
    ("outer", "estimator.variance_passes", "fit_variance_components"),
    ("outer", "estimator.fit", "_irls"),
    ("covariance", "estimator.fit", "stated_noise_model"),
    ("covariance", "estimator.uncertainty", "sampled_covariance"),
    ("covariance", "estimator.uncertainty", "fit_covariance"),
    ("estimate", "estimator.fit", "_build_estimate"),
    ("estimate", "estimator.fit", "_with_report"),
    ("auto", "estimator.auto", "fit_auto"),
)


class StageClock:
    """Exclusive wall time per stage and call counts per wrapped function, while installed."""

    def __init__(self, functions=STAGE_FUNCTIONS, timer=time.perf_counter) -> None:
        self.functions, self.timer = functions, timer
        self.seconds = dict.fromkeys(STAGES, 0.0)
        self.calls: dict[str, int] = {}
        self._stack: list[list[float]] = []  # [start, time in wrapped callees] per open call
        self._fits: list[dict] = []  # per open _fit: has a re-pairing changed its pairs?
        self._saved: list[tuple[object, str, object]] = []

    def reset(self) -> None:
        self.seconds = dict.fromkeys(STAGES, 0.0)
        self.calls = {}

    def install(self) -> list[str]:
        """Wrap what exists of ``functions`` (default :data:`STAGE_FUNCTIONS`); returns the names
        that were wrapped."""
        wrapped = []
        for stage, module_name, name in self.functions:
            module = sys.modules.get(module_name)  # loaded already: importing it here would move its
            if module is None:  # import out of the fresh fit's time
                continue
            original = getattr(module, name, None)
            if not callable(original):
                continue
            self._saved.append((module, name, original))
            setattr(module, name, self._wrap(stage, f"{module_name}.{name}", original))
            wrapped.append(f"{module_name}.{name}")
        return wrapped

    def uninstall(self) -> None:
        for module, name, original in reversed(self._saved):
            setattr(module, name, original)
        self._saved = []

    def _wrap(self, stage: str, key: str, original):
        clock = self

        def wrapper(*args, **kwargs):
            label = stage
            if key.endswith(".outer_search"):
                label = clock._outer_label(args, kwargs)
            if key.endswith("._fit"):
                clock._fits.append({"repaired": False})
            clock.calls[key] = clock.calls.get(key, 0) + 1
            clock._stack.append([clock.timer(), 0.0])
            try:
                out = original(*args, **kwargs)
            finally:
                start, inside = clock._stack.pop()
                elapsed = clock.timer() - start
                clock.seconds[label] += elapsed - inside
                if clock._stack:
                    clock._stack[-1][1] += elapsed
                if key.endswith("._fit"):
                    clock._fits.pop()
            if (
                key.endswith("._repair")
                and clock._fits
                and isinstance(out, tuple)
                and len(out) == 4
                and out[3] is not None
            ):
                clock._fits[-1]["repaired"] = True
            return out

        wrapper.__wrapped__ = original
        return wrapper

    def _outer_label(self, args, kwargs) -> str:
        """The stage of an outer search: "pairs" for a refinement fit (see the module's docstring)."""
        if not self._fits:
            return "outer"
        if self._fits[-1]["repaired"]:
            return "pairs"
        search = args[0] if args else kwargs.get("search")
        config = args[1] if len(args) > 1 else kwargs.get("config")
        wanted = tuple(getattr(config, "objectives", ()) or ())
        has = tuple(getattr(getattr(search, "problem", None), "objectives", ()) or ())
        return "pairs" if "A4" in wanted and "A4" not in has else "outer"


# ---- helpers -------------------------------------------------------------------------------------
def peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # Linux: KiB


def digest(obj) -> str:
    """SHA-256 over every array (and scalar) of a dataclass tree: equal digests, equal surveys."""
    import numpy as np

    h = hashlib.sha256()

    def visit(value, path):
        if dataclasses.is_dataclass(value) and not isinstance(value, type):
            for field in dataclasses.fields(value):
                visit(getattr(value, field.name), f"{path}.{field.name}")
        elif isinstance(value, np.ndarray):
            h.update(f"{path}:{value.dtype}:{value.shape}".encode())
            h.update(np.ascontiguousarray(value).tobytes())
        elif isinstance(value, dict):
            for k in sorted(value, key=str):
                visit(value[k], f"{path}[{k}]")
        elif isinstance(value, list | tuple):
            for i, v in enumerate(value):
                visit(v, f"{path}[{i}]")
        else:
            h.update(f"{path}={value!r}".encode())

    visit(obj, "")
    return h.hexdigest()


def _scenario(name: str, overrides: dict):
    from icesim.scenario import load

    return load(name).with_overrides(overrides)


# ---- modes ---------------------------------------------------------------------------------------
def mode_survey(a: dict) -> dict:
    from icesim.simulate import simulate
    from icesim.survey import write_survey, write_truth

    survey, truth = simulate(_scenario(a["scenario"], a.get("overrides", {})), a["seed"])
    write_survey(survey, a["out"])
    write_truth(truth, a["truth"])
    return {"digest": digest(survey), "truth_digest": digest(truth), "n_dvl": int(survey.dvl.t_s.size)}


def mode_simulate(a: dict) -> dict:
    t0 = time.perf_counter()
    from icesim.simulate import simulate_timed

    import_s = time.perf_counter() - t0
    scenario = _scenario(a["scenario"], a.get("overrides", {}))
    t0 = time.perf_counter()
    survey, truth, stages = simulate_timed(scenario, a["seed"])
    seconds = time.perf_counter() - t0
    mb = survey.multibeam
    return {
        "import_s": import_s,
        "seconds": seconds,
        "stages": stages,
        "digest": digest(survey),
        "truth_digest": digest(truth),
        "n_dvl": int(survey.dvl.t_s.size),
        "n_beams": 0 if mb is None else int(mb.range_m.size),
        "peak_rss_mb": peak_rss_mb(),
    }


def mode_fit(a: dict) -> dict:
    t0 = time.perf_counter()
    from estimator.config import method_preset
    from estimator.importers import open_survey

    fit_module = importlib.import_module("estimator.fit")  # the module: ``estimator.fit`` is the function
    import_s = time.perf_counter() - t0
    try:
        from estimator.heap import keep_freed_heap
    except ImportError:
        pass
    else:
        keep_freed_heap()
    t0 = time.perf_counter()
    survey = open_survey(a["survey"])
    read_s = time.perf_counter() - t0
    rss_before_fit_mb = peak_rss_mb()
    config = method_preset(a["method"]).replace(**a.get("set", {}))
    clock = StageClock()
    wrapped = clock.install()
    fits, est = [], None
    for _ in range(a.get("fits", 2)):
        clock.reset()
        t0 = time.perf_counter()
        est = fit_module.fit(survey, config)
        seconds = time.perf_counter() - t0
        stages = dict(clock.seconds)
        stages["other"] = max(seconds - sum(stages.values()), 0.0)
        d = est.diagnostics
        fits.append(
            {
                "seconds": seconds,
                "stages": stages,
                "calls": dict(clock.calls),
                "inner_solves": d.get("inner_solves"),
                "peak_rss_mb": peak_rss_mb(),
            }
        )
    clock.uninstall()
    out = {
        "import_s": import_s,
        "read_s": read_s,
        "n": int(est.n),
        "fits": fits,
        "wrapped": wrapped,
        "rss_before_fit_mb": rss_before_fit_mb,
        "peak_rss_mb": peak_rss_mb(),
    }
    if a.get("truth"):
        from experiments.metrics import evaluate
        from icesim.survey import read_truth

        out["rms_warp_m"] = float(evaluate(est, read_truth(a["truth"]))["rms_warp_m"])
    return out


def mode_results(a: dict) -> dict:
    """Fit ``methods`` on (scenario, seed) as a run of a sweep does; arrays to ``a["npz"]``."""
    import numpy as np

    from estimator import fit
    from estimator.config import method_preset
    from experiments.metrics import evaluate
    from icesim.simulate import simulate

    surveys: dict[bool, tuple] = {}
    arrays: dict[str, np.ndarray] = {}
    rows = {}
    for method in a["methods"]:
        config = method_preset(method)
        multibeam = config.pairs.source == "icp"  # as experiments.run.run_one decides
        if multibeam not in surveys:
            overrides = {} if multibeam else {"multibeam.enabled": False}
            surveys[multibeam] = simulate(_scenario(a["scenario"], overrides), a["seed"])
        survey, truth = surveys[multibeam]
        try:
            est = fit(survey, config)
        except Exception as exc:  # a failed fit is a result to compare, not a crash
            rows[method] = {"error": f"{type(exc).__name__}: {exc}"}
            continue
        metrics = {
            k: float(v)
            for k, v in evaluate(est, truth).items()
            if isinstance(v, int | float) and not isinstance(v, bool)
        }
        rows[method] = {"metrics": metrics, "n": int(est.n)}
        for name in (
            "sounding_b_m",
            "heading_control_rad",
            "position_control_m",
            "sounding_cov_b_m2",
            "sounding_shape_cov_b_m2",
        ):
            value = getattr(est, name, None)
            if value is not None:
                arrays[f"{method}/{name}"] = np.asarray(value)
    np.savez(a["npz"], **arrays)
    return {"rows": rows}


MODES = {"survey": mode_survey, "simulate": mode_simulate, "fit": mode_fit, "results": mode_results}


def main(argv: list[str]) -> int:
    mode, arguments = argv[0], json.loads(argv[1])
    result = MODES[mode](arguments)
    sys.stdout.write("USER_PATH_RESULT " + json.dumps(result) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
