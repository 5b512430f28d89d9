"""Navigation faults of a real dive: GPS fix errors, an INS position jump, an aborted mission.

Pure functions on the recorded navigation (:class:`estimator.io.NavRecord`, frame I = NED, metres,
seconds since the mission start) built by :func:`icesim.nav.make_nav_record` with exact fixes.
Both record faults are linear in the INS's back-smoothing (:mod:`icesim.nav`), so they are applied
to the finished record exactly as the back-smoothing would have spread them:

- GPS fix errors g₀ (deployment, t₀) and g₁ (recovery, T): the INS is initialised at the erroneous
  first fix, so its raw position gains g₀; the end misfit raw(T) − fix(T) gains g₀ − g₁, which the
  back-smoothing removes linearly: smoothed += g₀ + (t − t₀)/(T − t₀) (g₁ − g₀), velocity +=
  (g₁ − g₀)/(T − t₀), the fixes += g. Each horizontal component of g is N(0, ``gps_fix_sigma_m``²);
  the gross fix adds ``gps_gross_fix_m`` in a uniformly drawn horizontal direction to the fix
  ``gps_gross_fix``. The down component is 0 (the depth comes from the depth sensor).
- A burst of k = ``nav.gps_fixes_per_surfacing`` fixes per surfacing (:func:`icesim.nav.burst_fix_index`):
  fix i of surfacing s has the error e_si = g_s + j_si (+ the gross error on ONE fix, i drawn
  uniformly, of the burst ``gps_gross_fix``), j_si N(0, ``gps_fix_jitter_m``²) per horizontal axis,
  independent. The vehicle's own back-smoothing is a naive one: it anchors at the mean of each
  burst's fixes (each referred to the INS), so g above is the burst mean ē_s = mean_i e_si (a gross
  fix biases it by gross / k) and only the fixes differ by j and the gross error. A mid-mission
  surfacing's single fix stays exact (as before).
- INS jump J at t_j (a position reset, e.g. from a bad external aid): raw += J for t ≥ t_j; the end
  misfit gains J, so smoothed += J·[t ≥ t_j] − (t − t₀)/(T − t₀) J and velocity −= J/(T − t₀) (the
  INS's own velocity does not jump). |J| = ``ins_jump_m``, horizontal, direction uniform;
  t_j = the first nav sample at or after ``ins_jump_at_fraction`` × the mission.

Random draws: the faults stream's children "gps_fix" (4 normals for g₀, g₁ then one uniform angle;
then, with a burst and a gross fix, the gross fix's index in its burst, then, with a jitter,
2 × k × 2 normals for j) and "ins_jump" (one uniform angle), each drawn only when its fault is on.

Abort (``abort_fraction``): :func:`aborted_mission` ends the mission early; every record is then
simulated on the shorter mission, the recovery fix included.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from estimator.io import NavRecord
from icesim.fault_sections import Faults
from icesim.mission import MissionPath
from icesim.section_checks import ScenarioError

MIN_ABORT_SAMPLES = 10
"""An aborted mission keeps at least this many nav samples (else the scenario is refused)."""


@dataclass(frozen=True, eq=False)
class NavFaults:
    """What was injected into the navigation (truth, for evaluation only): ``gps_error_ned_m``
    (2, 3) m, the errors of the deployment and recovery anchors (one fix each: its error; a burst:
    the burst's mean); ``jump_t_s`` (k,) s and ``jump_ned_m`` (k, 3) m, the INS jumps (k = 0 or 1);
    ``fix_error_ned_m`` (2, b, 3) m, the error of each fix of the two bursts of b fixes, and
    ``gross_fix_index`` (surfacing 0 or 1, fix in its burst), or None without a gross fix."""

    gps_error_ned_m: np.ndarray
    jump_t_s: np.ndarray
    jump_ned_m: np.ndarray
    fix_error_ned_m: np.ndarray | None = None
    gross_fix_index: tuple[int, int] | None = None

    def __post_init__(self) -> None:
        if self.fix_error_ned_m is None:
            object.__setattr__(self, "fix_error_ned_m", self.gps_error_ned_m[:, None, :].copy())


def aborted_mission(mission: MissionPath, faults: Faults, clock_hz: float) -> MissionPath:
    """``mission`` ended at ``abort_fraction`` of its duration, rounded down to the nav clock
    (``clock_hz``); unchanged when ``abort_fraction`` is 0. Raises ScenarioError naming the key if
    fewer than :data:`MIN_ABORT_SAMPLES` nav samples would remain."""
    if faults.abort_fraction <= 0:
        return mission
    n = math.floor(faults.abort_fraction * mission.duration_s * clock_hz + 1e-9)
    if n < MIN_ABORT_SAMPLES:
        raise ScenarioError(
            f"scenario key 'faults.abort_fraction' = {faults.abort_fraction!r}: the aborted mission "
            f"would last {n / clock_hz:.6g} s, fewer than {MIN_ABORT_SAMPLES} nav samples")
    return dataclasses.replace(mission, duration_s=n / clock_hz)


def draw_nav_faults(faults: Faults, t_s: np.ndarray, rngs: dict[str, np.random.Generator],
                    fixes_per_surfacing: int = 1) -> NavFaults:
    """Draw the GPS fix errors (bursts of ``fixes_per_surfacing`` fixes) and the INS jump for the nav
    clock ``t_s`` (see the module docstring); zeros and no jump when they are off (nothing is drawn
    then)."""
    b = int(fixes_per_surfacing)
    fix = np.zeros((2, b, 3))
    gross_at = None
    if faults.any_gps:
        g = rngs["gps_fix"]
        common = np.zeros((2, 3))
        common[:, :2] = faults.gps_fix_sigma_m * g.standard_normal((2, 2))
        angle = g.uniform(0.0, 2.0 * math.pi)
        row = 0 if faults.gps_gross_fix == "start" else 1
        which = int(g.integers(b)) if b > 1 and faults.gps_gross_fix_m > 0 else 0
        fix = np.repeat(common[:, None, :], b, axis=1)
        if faults.gps_fix_jitter_m > 0:
            fix[:, :, :2] += faults.gps_fix_jitter_m * g.standard_normal((2, b, 2))
        fix[row, which, :2] += faults.gps_gross_fix_m * np.array([math.cos(angle), math.sin(angle)])
        gross_at = (row, which) if faults.gps_gross_fix_m > 0 else None
    # the anchors: one fix's error, or the burst's mean (the naive on-board smoother)
    gps = fix[:, 0, :].copy() if b == 1 else fix.mean(axis=1)
    if faults.ins_jump_m <= 0:
        return NavFaults(gps, np.zeros(0), np.zeros((0, 3)), fix, gross_at)
    angle = rngs["ins_jump"].uniform(0.0, 2.0 * math.pi)
    t_target = t_s[0] + faults.ins_jump_at_fraction * (t_s[-1] - t_s[0])
    k = int(np.searchsorted(t_s, t_target - 1e-9))
    jump = np.array([[faults.ins_jump_m * math.cos(angle), faults.ins_jump_m * math.sin(angle), 0.0]])
    return NavFaults(gps, np.array([float(t_s[k])]), jump, fix, gross_at)


def apply_nav_faults(nav: NavRecord, injected: NavFaults, faults: Faults) -> NavRecord:
    """The record ``nav`` (exact fixes at its first and last sample) with the injected faults
    spread by the back-smoothing (module docstring), and the stated fix σ's
    (``nav.gps_sigma_m`` = ``faults.gps_fix_sigma_m`` and ``nav.gps_jitter_sigma_m`` =
    ``faults.gps_fix_jitter_m``, each when it is > 0). Unchanged (the same
    object) when no navigation fault is on."""
    if not faults.any_gps and injected.jump_t_s.size == 0:
        return nav
    t = nav.t_s
    big_t = float(t[-1] - t[0])
    frac = ((t - t[0]) / big_t)[:, None]
    pos = np.array(nav.pos_ned_m, dtype=float)
    vel = np.array(nav.vel_ned_m_s, dtype=float)
    raw = None if nav.pos_raw_ned_m is None else np.array(nav.pos_raw_ned_m, dtype=float)
    for t_j, jump in zip(injected.jump_t_s, injected.jump_ned_m, strict=True):
        after = (t >= t_j)[:, None]
        pos += after * jump - frac * jump
        vel -= jump / big_t
        if raw is not None:
            raw += after * jump
    g0, g1 = injected.gps_error_ned_m
    pos += g0 + frac * (g1 - g0)
    vel += (g1 - g0) / big_t
    if raw is not None:
        raw += g0
    gps_t = np.array([t[0], t[-1]])
    gps = np.array(nav.gps_pos_ned_m, dtype=float)
    b = injected.fix_error_ned_m.shape[1]
    if b == 1 and gps.shape == (2, 3) and np.array_equal(nav.gps_t_s, gps_t):
        gps = gps + injected.gps_error_ned_m
    elif b > 1 and gps.shape[0] >= 2 * b:       # the bursts: the first and the last b rows
        gps[:b] += injected.fix_error_ned_m[0]
        gps[-b:] += injected.fix_error_ned_m[1]
    stated = faults.gps_fix_sigma_m if faults.gps_fix_sigma_m > 0 else nav.gps_sigma_m
    jitter = faults.gps_fix_jitter_m if faults.gps_fix_jitter_m > 0 else nav.gps_jitter_sigma_m
    return dataclasses.replace(nav, pos_ned_m=pos, vel_ned_m_s=vel, pos_raw_ned_m=raw, gps_pos_ned_m=gps,
                               gps_sigma_m=stated, gps_jitter_sigma_m=jitter)
