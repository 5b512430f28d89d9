"""Fault injection: what goes wrong in a real dive, applied to the simulated sensor records.

Pure functions: arrays + the :class:`~icesim.scenario.Faults` config + a random generator in,
faulted arrays and an index map out. :func:`icesim.simulate.simulate` calls them after the
sensors; with every fault off nothing is drawn and nothing changes.

Random streams: the simulator's ``faults`` stream (a child of ``SeedSequence(seed)``, see
:mod:`icesim.simulate`) is split into one child per fault kind, in the order of
:data:`FAULT_KINDS`. Each kind draws a fixed number of variates per ping (or per beam, or per
pair) whatever the other faults do, so turning one fault on leaves the others' draws unchanged.
Counts are exact: a fraction f of n items is ``round(f n)`` items, picked as those with the
smallest of n uniform keys (so a larger fraction picks a superset).

Times are seconds since the mission start on the simulator's true clock; frames as in
:mod:`icesim.sensors` (b iceberg, v vehicle FRD); metres, m/s.

DVL faults, applied in this order to the pings of the ping clock (``icesim.sensors.ping_times``):

1. outliers (``dvl_outlier_fraction``): on every v axis, independently, ± ``dvl_outlier_sigma``
   × σ_ping with a random sign (so the outlier's norm is √3 × sigma × σ_ping). σ_ping is the DVL's
   per-ping, per-axis velocity σ: model "paper" ``displacement_noise_fraction`` × |u| (the true
   velocity of that ping), model "physical" ``velocity_noise_m_s``.
2. sentinels (``dvl_sentinel_fraction``): every component of vel_v_m_s := −32768.0 (RDI "bad
   velocity"); the range is kept. A ping may be both an outlier and a sentinel.
3. dropout windows ``[start, start + dvl_dropout_duration_s)``: mode "missing" drops the pings,
   mode "lock_loss" sets every component of range_v_m and vel_v_m_s to −32768.0.
4. time jitter (``time_jitter_s``): t_logged = t + clip(σ z, ±0.4 × ping interval), z ~ N(0, 1),
   then clipped to the nav record's span. The clip keeps the order strict.
4b. clock (``dvl_clock_offset_s``, ``dvl_clock_drift_ppm``): the DVL stamps its pings on its own
   clock, t_logged += offset + drift × 1e-6 × t (t the true time); a ping whose logged time leaves
   the nav record's span is not logged (as a dropped ping). The truth keeps the true times
   (``Truth.dvl_t_true_s``).
5. duplicates (``duplicate_fraction`` of the ping clock; a dropped ping is not duplicated): an
   identical copy, same logged time, follows the ping.

The index map ``source_index`` gives, per logged ping, its index on the ping clock; the truth's
per-DVL-ping arrays are indexed by it, so they stay aligned with the logged record.

Multibeam spikes: ``round(multibeam_spike_fraction × n_valid)`` of the valid (finite) beams get a
range error N(0, ``multibeam_spike_m``²); a spiked range is reflected to stay positive,
|r + e|, and floored at 1 mm.

Loop closures (an external place-recognition record, built from the truth): the early and late
passes are as in ``estimator.loop_closure.early_late_passes`` with the FitConfig defaults (arc
fraction of the ice-relative distance travelled ≤ :data:`EARLY_FRACTION`, ≥ 1 −
:data:`LATE_FRACTION`), and the overlap is the late pass from the ping whose ice point is nearest
the first ping's (as ``estimator.loop_closure._overlap`` and ``experiments.map_metrics.truth_pairs``).
Every ``round(loop_closure_spacing_s × rate)``-th overlap ping is projected onto the early pass's
polyline of true ice points (``truth.dvl_point_b_m``); pairs closer than
:data:`PAIR_MAX_DISTANCE_M` are kept, with t_early interpolated between the two early pings. A
fraction ``false_pair_fraction`` get a wrong t_early, uniform in ice distance over the early pass
at least ``false_pair_min_offset_m`` (default 50 m, :data:`FALSE_MIN_SEPARATION_M`) and, if
``false_pair_max_offset_m`` > 0, at most that far from the true partner (uniform over both sides'
admissible intervals, clipped to the early pass). Pair times are on the true clock
(the front end stamps its own detections; DVL time jitter does not enter), and only pairs inside
the logged DVL span are kept. Pairs are kept through DVL dropouts (the front end does not need
the DVL).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.integrate import cumulative_trapezoid

from icesim.scenario import Dvl, Faults, ScenarioError

FAULT_KINDS = ("dvl_outlier", "dvl_dropout", "dvl_sentinel", "time_jitter", "duplicate",
               "multibeam_spike", "loop_closure", "gps_fix", "ins_jump", "multibeam_water_column",
               "multibeam_second_side")
"""One child stream each; new kinds are appended, so the older kinds' children do not change."""

RDI_NO_DATA = -32768.0
"""The value written for "no data" (one of ``estimator.io.DVL_SENTINELS``)."""

# Truth.dvl_fault_flags bits: which faults were injected into each logged DVL ping.
FAULT_OUTLIER = 1
FAULT_SENTINEL = 2
FAULT_LOCK_LOSS = 4
FAULT_DUPLICATE = 8  # the inserted copy
# Truth.multibeam_fault_flags bits.
FAULT_SPIKE = 1
FAULT_WATER_COLUMN = 2
FAULT_SECOND_SIDE = 4

JITTER_CLIP_FRACTION = 0.4      # of the ping interval
DROPOUT_REGION = (0.1, 0.9)     # drawn dropout windows lie in this fraction of the mission
EARLY_FRACTION = 0.3            # = estimator FitConfig.loop_early_fraction's default
LATE_FRACTION = 0.3             # = estimator FitConfig.loop_late_fraction's default
PAIR_MAX_DISTANCE_M = 2.0
FALSE_MIN_SEPARATION_M = 50.0  # = Faults.false_pair_min_offset_m's default
MIN_SPIKED_RANGE_M = 1e-3


def fault_rngs(parent: np.random.SeedSequence) -> dict[str, np.random.Generator]:
    """One generator per fault kind (:data:`FAULT_KINDS` order), children of ``parent``. Built from
    the spawn keys directly, so the result does not depend on ``parent``'s spawn counter."""
    return {kind: np.random.default_rng(np.random.SeedSequence(
        parent.entropy, spawn_key=(*parent.spawn_key, i), pool_size=parent.pool_size))
        for i, kind in enumerate(FAULT_KINDS)}


def pick(rng: np.random.Generator, n: int, fraction: float, eligible: np.ndarray | None = None
         ) -> np.ndarray:
    """Sorted indices of ``round(fraction × n_eligible)`` of ``n`` items (all, or those where the
    boolean ``eligible`` is true). Draws exactly ``n`` uniform keys."""
    keys = rng.random(n)
    if eligible is not None:
        keys[~eligible] = np.inf
        n_eligible = int(np.count_nonzero(eligible))
    else:
        n_eligible = n
    k = int(np.rint(fraction * n_eligible))
    if k == 0:
        return np.zeros(0, dtype=np.int64)
    return np.sort(np.argpartition(keys, k - 1)[:k]).astype(np.int64)


def velocity_sigma_m_s(cfg: Dvl, vel_true_v_m_s: np.ndarray) -> np.ndarray:
    """The DVL's per-ping, per-axis velocity σ (m/s), (n,): model "paper" f × |u| of the ping,
    model "physical" ``velocity_noise_m_s``."""
    if cfg.noise_model == "paper":
        return cfg.displacement_noise_fraction * np.linalg.norm(vel_true_v_m_s, axis=1)
    return np.full(vel_true_v_m_s.shape[0], cfg.velocity_noise_m_s)


def dropout_windows_s(faults: Faults, duration_s: float, rng: np.random.Generator) -> np.ndarray:
    """DVL dropout windows (k, 2) of [start, end) s, sorted by start. Given starts must keep their
    window inside the mission; otherwise ``dvl_dropout_count`` starts are drawn uniformly in the
    middle 80 % of the mission without overlap (uniform spacings: k sorted uniforms on the free
    length, each shifted by the windows before it). Raises ScenarioError naming the key."""
    d = faults.dvl_dropout_duration_s
    if faults.dvl_dropout_start_s:
        starts = np.asarray(faults.dvl_dropout_start_s, dtype=float)
        for i, s in enumerate(starts):
            if s + d > duration_s:
                raise ScenarioError(
                    f"scenario key 'faults.dvl_dropout_start_s[{i}]' = {float(s)!r}: the window "
                    f"[{float(s):.6g}, {float(s) + d:.6g}] s must lie inside the mission "
                    f"[0, {duration_s:.6g}] s")
        starts = np.sort(starts)
        return np.column_stack([starts, starts + d])
    k = faults.dvl_dropout_count
    if k == 0:
        return np.zeros((0, 2))
    lo = DROPOUT_REGION[0] * duration_s
    free = (DROPOUT_REGION[1] - DROPOUT_REGION[0]) * duration_s - k * d
    if free < 0:
        raise ScenarioError(
            f"scenario key 'faults.dvl_dropout_count' = {k}: {k} windows of {d:.6g} s do not fit "
            f"without overlap in the middle 80 % of the {duration_s:.6g} s mission")
    starts = lo + np.sort(rng.uniform(0.0, free, k)) + d * np.arange(k)
    return np.column_stack([starts, starts + d])


@dataclass(frozen=True, eq=False)
class DvlFaultResult:
    """The DVL record as logged after the faults, and its map to the ping clock.

    ``t_s`` (m,) logged times, s; ``range_v_m``, ``vel_v_m_s`` (m, 3) in v; ``source_index`` (m,)
    int64 index of each logged ping on the input ping clock; ``fault_flags`` (m,) uint8 FAULT_*
    bits; ``dropout_windows_s`` (k, 2) [start, end) on the true clock."""

    t_s: np.ndarray
    range_v_m: np.ndarray
    vel_v_m_s: np.ndarray
    source_index: np.ndarray
    fault_flags: np.ndarray
    dropout_windows_s: np.ndarray


def apply_dvl_faults(t_s: np.ndarray, range_v_m: np.ndarray, vel_v_m_s: np.ndarray,
                     sigma_v_m_s: np.ndarray, faults: Faults, rngs: dict[str, np.random.Generator], *,
                     duration_s: float, ping_interval_s: float, t_bounds_s: tuple[float, float]
                     ) -> DvlFaultResult:
    """Apply the DVL faults (module docstring, steps 1–5) to the pings (t_s (n,) true times;
    range_v_m, vel_v_m_s (n, 3) as measured; sigma_v_m_s (n,) from :func:`velocity_sigma_m_s`).
    ``t_bounds_s`` = the nav record's span, which jittered times must not leave."""
    n = t_s.size
    t_log = np.array(t_s, dtype=float)
    r = np.array(range_v_m, dtype=float)
    u = np.array(vel_v_m_s, dtype=float)
    flags = np.zeros(n, dtype=np.uint8)
    if faults.dvl_outlier_fraction > 0:
        g = rngs["dvl_outlier"]
        idx = pick(g, n, faults.dvl_outlier_fraction)
        signs = np.where(g.random((n, 3)) < 0.5, -1.0, 1.0)
        u[idx] += faults.dvl_outlier_sigma * sigma_v_m_s[idx, None] * signs[idx]
        flags[idx] |= FAULT_OUTLIER
    if faults.dvl_sentinel_fraction > 0:
        idx = pick(rngs["dvl_sentinel"], n, faults.dvl_sentinel_fraction)
        u[idx] = RDI_NO_DATA
        flags[idx] |= FAULT_SENTINEL
    windows = np.zeros((0, 2))
    keep = np.ones(n, dtype=bool)
    if faults.n_dropouts > 0:
        windows = dropout_windows_s(faults, duration_s, rngs["dvl_dropout"])
        inside = np.zeros(n, dtype=bool)
        for start, end in windows:
            inside |= (t_s >= start) & (t_s < end)
        if faults.dvl_dropout_mode == "lock_loss":
            r[inside] = RDI_NO_DATA
            u[inside] = RDI_NO_DATA
            flags[inside] |= FAULT_LOCK_LOSS
        else:
            keep = ~inside
    if faults.time_jitter_s > 0:
        cap = JITTER_CLIP_FRACTION * ping_interval_s
        z = rngs["time_jitter"].standard_normal(n)
        t_log = np.clip(t_log + np.clip(faults.time_jitter_s * z, -cap, cap), *t_bounds_s)
    if faults.clock_error:  # 4b: the DVL's own clock; pings stamped outside the nav span are lost
        t_log = t_log + faults.dvl_clock_offset_s + 1e-6 * faults.dvl_clock_drift_ppm * t_s
        keep &= (t_log >= t_bounds_s[0]) & (t_log <= t_bounds_s[1])
    dup = np.zeros(n, dtype=bool)
    if faults.duplicate_fraction > 0:
        dup[pick(rngs["duplicate"], n, faults.duplicate_fraction)] = True
    kept = np.flatnonzero(keep)
    source = np.repeat(kept, 1 + dup[kept].astype(np.int64)).astype(np.int64)
    out_flags = flags[source]
    out_flags[1:][source[1:] == source[:-1]] |= FAULT_DUPLICATE
    return DvlFaultResult(t_log[source], r[source], u[source], source, out_flags, windows)


def apply_multibeam_spikes(range_m: np.ndarray, faults: Faults, rng: np.random.Generator
                           ) -> tuple[np.ndarray, np.ndarray]:
    """Spike ``round(multibeam_spike_fraction × n_valid)`` valid beams of ``range_m`` (P, B), m.
    Returns the spiked ranges and the (P, B) uint8 FAULT_SPIKE flags."""
    flags = np.zeros(range_m.shape, dtype=np.uint8)
    if faults.multibeam_spike_fraction <= 0 or range_m.size == 0:
        return range_m, flags
    flat = range_m.ravel()
    idx = pick(rng, flat.size, faults.multibeam_spike_fraction, eligible=np.isfinite(flat))
    err = faults.multibeam_spike_m * rng.standard_normal(flat.size)
    out = flat.copy()
    out[idx] = np.maximum(np.abs(flat[idx] + err[idx]), MIN_SPIKED_RANGE_M)
    flags.ravel()[idx] = FAULT_SPIKE
    return out.reshape(range_m.shape), flags


@dataclass(frozen=True, eq=False)
class LoopClosures:
    """Loop-closure pairs as emitted (``t_late_s``, ``t_early_s``, s) and their truth:
    ``true_t_early_s`` the true partner's time, ``false`` (bool) which pairs are wrong, and
    ``distance_m`` the true distance from the late ice point to the early polyline."""

    t_late_s: np.ndarray
    t_early_s: np.ndarray
    true_t_early_s: np.ndarray
    false: np.ndarray
    distance_m: np.ndarray

    @classmethod
    def empty(cls) -> LoopClosures:
        z = np.zeros(0)
        return cls(z, z.copy(), z.copy(), np.zeros(0, dtype=bool), z.copy())


def ice_distance_m(t_s: np.ndarray, vel_v_m_s: np.ndarray) -> np.ndarray:
    """Cumulative ice-relative distance travelled (m) at each ping: the trapezoid integral of the
    horizontal |u| (as ``estimator.observations.build_observations``)."""
    speed = np.linalg.norm(vel_v_m_s[:, :2], axis=1)
    return cumulative_trapezoid(speed, x=t_s, initial=0.0)


def _project_polyline(points: np.ndarray, query: np.ndarray, chunk: int = 64
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Nearest point of the polyline ``points`` (m, 3) to each query (q, 3): segment j, α, distance."""
    a, ab = points[:-1], np.diff(points, axis=0)
    ab2 = np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-300)
    js, als, ds = [], [], []
    for lo in range(0, query.shape[0], chunk):
        q = query[lo:lo + chunk, None, :]
        alpha = np.clip(np.einsum("qmk,mk->qm", q - a[None], ab) / ab2, 0.0, 1.0)
        dist = np.linalg.norm(a[None] + alpha[..., None] * ab[None] - q, axis=2)
        j = np.argmin(dist, axis=1)
        rows = np.arange(j.size)
        js.append(j)
        als.append(alpha[rows, j])
        ds.append(dist[rows, j])
    if not js:
        return np.zeros(0, dtype=np.int64), np.zeros(0), np.zeros(0)
    return np.concatenate(js).astype(np.int64), np.concatenate(als), np.concatenate(ds)


def loop_closure_pairs(t_s: np.ndarray, point_b_m: np.ndarray, vel_v_m_s: np.ndarray, faults: Faults,
                       rng: np.random.Generator, t_span_s: tuple[float, float]) -> LoopClosures:
    """The loop-closure record from the truth of the ping clock (t_s (n,), true ice points
    point_b_m (n, 3), true velocities vel_v_m_s (n, 3)); see the module docstring. ``t_span_s``:
    the logged DVL record's span, which both times of every pair must lie in."""
    if not faults.loop_closures or t_s.size < 3:
        return LoopClosures.empty()
    s = ice_distance_m(t_s, vel_v_m_s)
    frac = s / max(float(s[-1]), 1e-12)
    early = np.flatnonzero(frac <= EARLY_FRACTION)   # contiguous from ping 0
    late = np.flatnonzero(frac >= 1.0 - LATE_FRACTION)
    if early.size < 2 or late.size < 1:
        return LoopClosures.empty()
    k0 = int(np.argmin(np.linalg.norm(point_b_m[late] - point_b_m[0], axis=1)))
    overlap = late[k0:]
    step = max(1, round(faults.loop_closure_spacing_s / float(np.median(np.diff(t_s)))))
    query = overlap[::step]
    j, alpha, dist = _project_polyline(point_b_m[early], point_b_m[query])
    t_early = (1.0 - alpha) * t_s[early[j]] + alpha * t_s[early[j] + 1]
    t_late = t_s[query]
    # a projection clamped to the very start of the early pass lies off it: not the same ice
    keep = ((dist < PAIR_MAX_DISTANCE_M) & ~((j == 0) & (alpha <= 0.0))
            & (t_early >= t_span_s[0]) & (t_late <= t_span_s[1]))
    t_late, t_true, dist = t_late[keep], t_early[keep], dist[keep]
    p = t_late.size
    wrong = pick(rng, p, faults.false_pair_fraction)
    u = rng.random(p)
    t_out = t_true.copy()
    if wrong.size:
        s_lo = float(np.interp(max(float(t_s[early[0]]), t_span_s[0]), t_s, s))
        s_hi = float(s[early[-1]])
        s_true = np.interp(t_true[wrong], t_s, s)
        lo_m, hi_m = faults.false_pair_min_offset_m, faults.false_pair_max_offset_m
        below_hi = np.minimum(s_true - lo_m, s_hi)
        above_lo = np.maximum(s_true + lo_m, s_lo)
        # the bounded case: [s − hi, s − lo] ∪ [s + lo, s + hi] within the early pass
        below_lo = np.maximum(s_true - hi_m, s_lo) if hi_m > 0 else s_lo
        above_hi = np.minimum(s_true + hi_m, s_hi) if hi_m > 0 else s_hi
        len_below = np.maximum(below_hi - below_lo, 0.0)
        len_above = np.maximum(above_hi - above_lo, 0.0)
        total = len_below + len_above
        if (total <= 0).any():
            band = f"{lo_m} m" + (f" (and at most {hi_m} m)" if hi_m > 0 else "")
            raise ScenarioError(
                f"scenario key 'faults.false_pair_fraction' = {faults.false_pair_fraction!r}: the early "
                f"pass ({s_hi - s_lo:.6g} m of ice) has no point at least {band} from a true "
                "partner to draw a false one from")
        x = u[wrong] * total
        s_wrong = np.where(x < len_below, below_lo + x, above_lo + (x - len_below))
        t_out[wrong] = np.interp(s_wrong, s[early], t_s[early])
    false = np.zeros(p, dtype=bool)
    false[wrong] = True
    return LoopClosures(t_late, t_out, t_true, false, dist)
