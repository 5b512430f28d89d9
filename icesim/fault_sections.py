"""The scenario's ``[faults]`` section: a frozen, validated dataclass (re-exported by
:mod:`icesim.sections` and :mod:`icesim.scenario`). The simulator injects each fault
(:mod:`icesim.faults`, :mod:`icesim.nav_faults`, :mod:`icesim.multibeam_faults`); every default
means "no fault", and a scenario that leaves the new keys unset simulates bit for bit as before.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from icesim.section_checks import (
    check_bool,
    check_finite_number,
    check_fraction,
    check_positive,
    check_unit_interval,
    fail,
)

GROSS_FIX_AT = ("start", "end")
"""Where ``faults.gps_gross_fix_m`` is put: the deployment fix (t = 0) or the recovery fix."""


@dataclass(frozen=True)
class Faults:
    """Injected sensor faults and an external loop-closure record (see :mod:`icesim.faults`).

    Every default means "no fault": a scenario without a ``[faults]`` table simulates exactly as
    before. Faults are not noise: ``simulate(..., noise_free=True)`` still applies them. Times are
    seconds since the mission start, on the simulator's true clock.

    - ``dvl_outlier_fraction`` of the DVL pings get a velocity outlier: on every v axis, with an
      independent random sign, ``dvl_outlier_sigma`` × the DVL's per-ping velocity σ (noise model
      "paper": displacement_noise_fraction × |u| of that ping; "physical": velocity_noise_m_s).
    - ``dvl_dropout_count`` windows of ``dvl_dropout_duration_s`` in which the DVL loses ice lock,
      starting at ``dvl_dropout_start_s`` (if given, its length sets the count) or else at times
      drawn uniformly, without overlap, in the middle 80 % of the mission. ``dvl_dropout_mode``:
      "missing" (no pings are logged in the window) or "lock_loss" (pings are logged with the RDI
      no-data value −32768.0 in every component of range_v_m and vel_v_m_s).
    - ``dvl_sentinel_fraction`` of the pings are isolated RDI "bad velocity" pings: every
      component of vel_v_m_s is −32768.0 (the range is kept).
    - ``time_jitter_s``: σ (s) of Gaussian jitter on the logged DVL times, clipped to ±0.4 × the
      ping interval (so the order is kept) and to the nav record's span.
    - ``duplicate_fraction`` of the pings are logged twice: an identical copy (same time) follows.
    - ``multibeam_spike_fraction`` of the valid multibeam beams get a range error
      N(0, ``multibeam_spike_m``²) (reflected to stay > 0).
    - ``loop_closures``: also emit a place-recognition record of (t_late, t_early) pairs, one per
      ``loop_closure_spacing_s`` of the late overlap pass, of which ``false_pair_fraction`` get a
      wrong t_early whose ice distance (along the early pass) from the true partner is at least
      ``false_pair_min_offset_m`` (default 50 m) and at most ``false_pair_max_offset_m`` (0, the
      default: no upper bound). E.g. 3 and 20: a near miss along the wall, the hard case for ICP.

    Navigation faults (:mod:`icesim.nav_faults`):

    - ``gps_fix_sigma_m``: σ (m) per horizontal axis of the error of both GPS fixes (deployment at
      t = 0, recovery at the end), which the INS's back-smoothing uses as they are; the survey
      states it as the receiver's σ (``nav.gps_sigma_m``, a datasheet figure, not the draw).
    - ``gps_gross_fix_m``: one gross fix, this far off (m, horizontal, random direction) on top,
      at ``gps_gross_fix`` = "end" (recovery, the default) or "start" (deployment); with a burst of
      fixes per surfacing (``nav.gps_fixes_per_surfacing`` > 1) on one fix of that burst, drawn
      uniformly.
    - ``gps_fix_jitter_m``: σ (m) per horizontal axis of an independent error of each fix, on top of
      its surfacing's common error (σ ``gps_fix_sigma_m``); stated as ``nav.gps_jitter_sigma_m``.
    - ``ins_jump_m``: an INS position reset: at ``ins_jump_at_fraction`` of the mission the INS's
      position jumps by this much (m, horizontal, random direction) and stays shifted; its velocity
      does not jump. The back-smoothing spreads the end misfit (which contains the jump) linearly.
    - ``abort_fraction`` in (0, 1): the mission is aborted at this fraction of its planned duration
      (rounded down to the nav clock): the vehicle surfaces there, every record ends there and the
      recovery fix is taken there. 0 (default): not aborted.

    DVL clock (:mod:`icesim.faults`): the DVL's logged times are on its own clock,
    t_dvl = t + ``dvl_clock_offset_s`` + ``dvl_clock_drift_ppm`` × 1e-6 × t (t on the INS's, the
    true, clock); pings whose logged time leaves the nav record's span are not logged.

    Multibeam returns from what is not the wall (:mod:`icesim.multibeam_faults`):

    - ``multibeam_water_column_fraction`` of all beams (with or without an ice return) return from
      the water column (fish, bubbles): a range uniform between 1 m and the ice's range (or
      ``multibeam.max_range_m`` where the beam saw no ice).
    - ``multibeam_second_side_fraction`` of the valid beams are tried for a return from the second
      side of the ice: the range of the beam's ray to its next crossing of the keel's surface
      beyond the first (the far wall of a narrow ice tongue), if that lies within
      ``multibeam.max_range_m``; a tried beam without one keeps its range.
    """

    dvl_outlier_fraction: float = 0.0
    dvl_outlier_sigma: float = 10.0
    dvl_dropout_count: int = 0
    dvl_dropout_duration_s: float = 60.0
    dvl_dropout_start_s: tuple[float, ...] = ()
    dvl_dropout_mode: str = "missing"
    dvl_sentinel_fraction: float = 0.0
    time_jitter_s: float = 0.0
    duplicate_fraction: float = 0.0
    multibeam_spike_fraction: float = 0.0
    multibeam_spike_m: float = 5.0
    loop_closures: bool = False
    loop_closure_spacing_s: float = 10.0
    false_pair_fraction: float = 0.0
    false_pair_min_offset_m: float = 50.0
    false_pair_max_offset_m: float = 0.0
    gps_fix_sigma_m: float = 0.0
    gps_gross_fix_m: float = 0.0
    gps_gross_fix: str = "end"
    gps_fix_jitter_m: float = 0.0
    dvl_clock_offset_s: float = 0.0
    dvl_clock_drift_ppm: float = 0.0
    abort_fraction: float = 0.0
    ins_jump_m: float = 0.0
    ins_jump_at_fraction: float = 0.5
    multibeam_water_column_fraction: float = 0.0
    multibeam_second_side_fraction: float = 0.0

    def __post_init__(self) -> None:
        check_unit_interval("faults", self, "dvl_outlier_fraction", "dvl_sentinel_fraction",
                             "duplicate_fraction", "multibeam_spike_fraction", "false_pair_fraction",
                             "multibeam_water_column_fraction", "multibeam_second_side_fraction")
        if self.dvl_sentinel_fraction >= 1:
            fail("faults.dvl_sentinel_fraction", self.dvl_sentinel_fraction,
                  "must be < 1 (a DVL record needs at least two valid pings)")
        check_positive("faults", self, "dvl_outlier_sigma", "time_jitter_s", "multibeam_spike_m",
                        "false_pair_max_offset_m", "gps_fix_sigma_m", "gps_gross_fix_m", "gps_fix_jitter_m",
                        "ins_jump_m",
                        allow_zero=True)
        check_positive("faults", self, "dvl_dropout_duration_s", "loop_closure_spacing_s",
                       "false_pair_min_offset_m")
        count = self.dvl_dropout_count
        if not isinstance(count, int) or isinstance(count, bool) or count < 0:
            fail("faults.dvl_dropout_count", count, "must be an integer >= 0")
        starts = self.dvl_dropout_start_s
        if not isinstance(starts, tuple):
            fail("faults.dvl_dropout_start_s", starts, "must be a list of start times [s]")
        for i, v in enumerate(starts):
            if not isinstance(v, int | float) or isinstance(v, bool) or not math.isfinite(v) or v < 0:
                fail(f"faults.dvl_dropout_start_s[{i}]", v, "must be a finite number >= 0")
        if starts and count not in (0, len(starts)):
            fail("faults.dvl_dropout_count", count,
                  f"disagrees with the {len(starts)} given dvl_dropout_start_s (leave it 0)")
        if self.dvl_dropout_mode not in ("missing", "lock_loss"):
            fail("faults.dvl_dropout_mode", self.dvl_dropout_mode, "must be 'missing' or 'lock_loss'")
        check_bool("faults", self, "loop_closures")
        if 0 < self.false_pair_max_offset_m < self.false_pair_min_offset_m:
            fail("faults.false_pair_max_offset_m", self.false_pair_max_offset_m,
                 f"must be 0 (no bound) or >= false_pair_min_offset_m = {self.false_pair_min_offset_m!r}")
        if self.gps_gross_fix not in GROSS_FIX_AT:
            fail("faults.gps_gross_fix", self.gps_gross_fix, "must be 'start' or 'end'")
        check_finite_number("faults.dvl_clock_offset_s", self.dvl_clock_offset_s)
        check_finite_number("faults.dvl_clock_drift_ppm", self.dvl_clock_drift_ppm)
        if abs(self.dvl_clock_offset_s) > 60.0:
            fail("faults.dvl_clock_offset_s", self.dvl_clock_offset_s, "must lie in [-60, 60] s")
        if abs(self.dvl_clock_drift_ppm) > 1e4:
            fail("faults.dvl_clock_drift_ppm", self.dvl_clock_drift_ppm, "must lie in [-1e4, 1e4] ppm")
        check_fraction("faults", self, "abort_fraction")
        check_unit_interval("faults", self, "ins_jump_at_fraction")
        if not 0 < self.ins_jump_at_fraction < 1:
            fail("faults.ins_jump_at_fraction", self.ins_jump_at_fraction, "must lie in (0, 1)")

    @property
    def n_dropouts(self) -> int:
        """The number of DVL dropout windows (the given starts' count, else dvl_dropout_count)."""
        return len(self.dvl_dropout_start_s) or self.dvl_dropout_count

    @property
    def clock_error(self) -> bool:
        """Whether the DVL's clock differs from the INS's."""
        return bool(self.dvl_clock_offset_s != 0 or self.dvl_clock_drift_ppm != 0)

    @property
    def any_dvl(self) -> bool:
        """Whether any DVL fault is switched on."""
        return bool(self.dvl_outlier_fraction > 0 or self.n_dropouts > 0 or self.dvl_sentinel_fraction > 0
                    or self.time_jitter_s > 0 or self.duplicate_fraction > 0 or self.clock_error)

    @property
    def any_gps(self) -> bool:
        """Whether a GPS fix error is switched on."""
        return bool(self.gps_fix_sigma_m > 0 or self.gps_gross_fix_m > 0 or self.gps_fix_jitter_m > 0)
