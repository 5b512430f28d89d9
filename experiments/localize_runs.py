"""One localisation run, truth meets estimate: map a scenario, return to it, localise, score.

``run_localize(spec)`` simulates the mapping survey (multibeam off: the map is the DVL soundings),
fits it with ``spec["method"]``, simulates the return mission (``icesim.return_mission``) of the
same scenario and seed ``spec["hours"]`` h later, draws the ship's sighting of the map's b origin
uniformly within ``spec["prior_m"]`` of the truth and runs :func:`estimator.localize.localize` with
that radius. The estimate's b and the true b differ by the map's rigid gauge: the best rigid motion
of the map's soundings onto their true points (``experiments.metrics.rigid_align_2d``) maps one on
the other (x_true = R(θ) x_map + t, ψ_true = ψ_map − θ, the map's origin at o_true + R(ψ_true) t).

The row (units in the names): the status, the time and the wall distance to convergence, the
vehicle's position error in b (median after convergence, final), the heading error (median after
convergence, final; deg), the fitted rate's and velocity's relative errors, the final errors in
units of the reported σ and ``confident_wrong`` (the truth outside the final 3σ, on position or
heading, without a multimodal or lost status), the map's rms warp, the filter's CPU time.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np


def _at(t: np.ndarray, t_src: np.ndarray, values: np.ndarray) -> np.ndarray:
    values = np.asarray(values, dtype=np.float64)
    if values.ndim == 1:
        return np.interp(t, t_src, values)
    return np.stack([np.interp(t, t_src, values[:, j]) for j in range(values.shape[1])], axis=1)


def run_localize(spec: dict[str, Any]) -> dict[str, Any]:
    """One run (see the module docstring); a failure is a row with its error, not a crash."""
    row: dict[str, Any] = dict(spec)
    try:
        row.update(_run(spec))
    except Exception as exc:  # a failed run is a result, not a crash
        row.update(status="failed", error=f"{type(exc).__name__}: {exc}")
    return {k: _plain(v) for k, v in row.items()}


def _plain(value: Any) -> Any:
    """JSON-ready: numpy scalars as Python numbers, a non-finite float as None."""
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not np.isfinite(value):
        return None
    return value


def _run(spec: dict[str, Any]) -> dict[str, Any]:
    from estimator import fit, method_preset
    from estimator.frames import rotate
    from estimator.localize import LocalizeConfig, MapField, localize
    from experiments.metrics import rigid_align_2d, rms_warp_m
    from icesim.return_mission import simulate_return
    from icesim.scenario import load
    from icesim.simulate import simulate

    seed = int(spec["seed"])
    scenario = load(spec["scenario"]).with_overrides({"multibeam.enabled": False, **spec.get("set", {})})
    survey, truth = simulate(scenario, seed)
    est = fit(survey, method_preset(spec["method"]))
    true_pts = truth.dvl_point_b_m[est.ping_index, :2]
    rigid = rigid_align_2d(est.sounding_b_m[:, :2], true_pts)
    warp = rms_warp_m(est.sounding_b_m[:, :2], true_pts)
    plan = {"hours_after": float(spec["hours"]), "length_m": float(spec["length_m"]),
            "start_bearing_deg": float(spec.get("bearing_deg", (seed * 137) % 360)),
            **spec.get("plan", {})}
    ret, rtruth = simulate_return(scenario, seed, plan)
    field = MapField.from_estimate(est)
    rng = np.random.default_rng([seed, 22])
    t0 = rtruth.motion_t_s
    psi0 = rtruth.motion_heading_rad
    o_map = rtruth.motion_pos_ned_m[:, :2] + rotate(psi0, np.broadcast_to(rigid.offset_m, (t0.size, 2)))
    r, a = float(spec["prior_m"]) * np.sqrt(rng.random()), rng.uniform(0, 2 * np.pi)
    prior = o_map[0] + r * np.array([np.cos(a), np.sin(a)])
    config = LocalizeConfig(prior_radius_m=float(spec["prior_m"]), seed=seed,
                            n_particles=int(spec.get("particles", 20000)))
    clock = time.process_time()
    res = localize(field, ret, prior, config)
    cpu = time.process_time() - clock
    t = res.t_s
    pos_true = _at(t, t0, rtruth.vehicle_pos_b_m[:, :2])
    pos_err = np.linalg.norm(rigid.apply(res.pos_b_m) - pos_true, axis=1)
    psi_true = _at(t, t0, np.unwrap(psi0))
    head_err = np.rad2deg(np.angle(np.exp(1j * (res.heading_rad - rigid.angle_rad - psi_true))))
    o_true = _at(t, t0, o_map)
    mission_s = float(t[-1] - t[0])
    wall = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pos_true, axis=0), axis=1))])
    out: dict[str, Any] = {
        "status": res.status, "mission_s": mission_s, "distance_m": float(wall[-1]),
        "filter_cpu_s": cpu, "realtime_factor": mission_s / cpu if cpu > 0 else float("inf"),
        "map_rms_warp_m": warp, "final_pos_err_m": float(pos_err[-1]),
        "final_pos_sigma_m": float(res.pos_sigma_m[-1]), "final_heading_err_deg": float(head_err[-1]),
        "final_heading_sigma_deg": float(np.rad2deg(res.heading_sigma_rad[-1])),
        "final_origin_err_m": float(np.linalg.norm(res.origin_ned_m[-1] - o_true[-1])),
        "converged_t_s": res.converged_t_s, "n_modes_final": int(res.n_modes[-1]),
    }
    # σ-normalised final errors: the position's radius against its 1-σ radius, the heading's |error| / σ
    out["final_pos_err_sigmas"] = out["final_pos_err_m"] / max(out["final_pos_sigma_m"], 1e-12)
    out["final_heading_err_sigmas"] = (abs(out["final_heading_err_deg"])
                                       / max(out["final_heading_sigma_deg"], 1e-12))
    outside = out["final_pos_err_sigmas"] > 3.0 or out["final_heading_err_sigmas"] > 3.0
    out["end_outside_3sigma"] = bool(outside)
    out["confident_wrong"] = bool(outside and res.status not in ("multimodal", "lost"))
    if res.converged_t_s is not None:
        after = t >= res.converged_t_s
        out["converge_distance_m"] = float(np.interp(res.converged_t_s, t, wall))
        out["pos_err_after_m"] = float(np.median(pos_err[after]))
        out["heading_err_after_deg"] = float(np.median(np.abs(head_err[after])))
        if res.rate_fit_rad_s is not None:
            span = slice(int(np.argmax(after)), t.size)
            rate_true = float(np.polyfit(t[span], psi_true[span], 1)[0])
            vel_true = np.polyfit(t[span], o_true[span], 1)[0]
            out["rate_true_deg_h"] = float(np.rad2deg(rate_true) * 3600)
            out["rate_fit_deg_h"] = float(np.rad2deg(res.rate_fit_rad_s) * 3600)
            out["rate_rel_err"] = abs(res.rate_fit_rad_s - rate_true) / max(abs(rate_true), 1e-12)
            out["velocity_rel_err"] = float(np.linalg.norm(res.velocity_ned_m_s - vel_true)
                                            / max(np.linalg.norm(vel_true), 1e-12))
    return out
