"""How good the blind perception is: estimator and contact detector against ground truth.

The reference controller sees only the IMU and the encoders (paper Sec. III-H: an
orientation filter and a linear Kalman filter for position and velocity; Sec. III-A: a
contact detector fusing the gait-phase prior, foot height and an estimated foot force,
ref. [11]). :class:`PerceptionRecorder` compares what it estimates, tick by tick, with the
simulator's truth and reports (``finish()``, a flat JSON-ready dict):

* ``velocity_rmse_mps`` (3-D), ``velocity_xy_rmse_mps`` (horizontal), ``height_rmse_m``:
  estimated minus true trunk velocity (world) and height, over the steady state
  (``t ≥ settle_s``);
* ``roll_rmse_deg``, ``pitch_rmse_deg``; ``yaw_drift_deg``: the yaw error at the end
  (yaw is not observable from the IMU and the legs, only integrated);
* contact, per leg and tick over the steady state, the detector's ŝ against the true
  contact (a foot geom in a MuJoCo contact): ``contact_precision``, ``contact_recall``,
  ``contact_accuracy``;
* contact events, as ref. [11] reports its detector: each true touchdown (lift-off) is
  matched with the nearest detected touchdown (lift-off) of the same leg within
  ``match_window_s``; ``touchdown_detected`` is the matched fraction, ``touchdown_delay_ms``
  the mean of detected minus true time (positive: late), ``touchdown_delay_std_ms`` its
  spread, ``touchdown_false`` the detected touchdowns matched to no true one; the same for
  ``liftoff_*``. A true touchdown is a first contact after at least ``debounce_s`` without
  one (a foot bouncing at impact is one touchdown); a lift-off is a loss of contact
  followed by at least ``debounce_s`` without contact. Detected events use the same rule.

Only arrays and duck-typed records come in (an estimate with ``position``, ``velocity`` and
``rpy``, a contact estimate with ``contact``), so this module imports no controller.
"""

from __future__ import annotations

import math

import numpy as np

_NO_CONTACT = np.zeros(4, dtype=bool)

PERCEPTION_KEYS = (
    "velocity_rmse_mps",
    "velocity_xy_rmse_mps",
    "height_rmse_m",
    "roll_rmse_deg",
    "pitch_rmse_deg",
    "yaw_drift_deg",
    "contact_precision",
    "contact_recall",
    "contact_accuracy",
    "touchdown_events",
    "touchdown_detected",
    "touchdown_delay_ms",
    "touchdown_delay_std_ms",
    "touchdown_false",
    "liftoff_events",
    "liftoff_detected",
    "liftoff_delay_ms",
    "liftoff_delay_std_ms",
    "liftoff_false",
)


def true_foot_contacts(data, foot_geom_ids: np.ndarray, lut: np.ndarray | None = None) -> np.ndarray:
    """(4,) bool: which foot geoms are in a MuJoCo contact now (legs FR, FL, HR, HL).
    ``lut`` (optional, for speed): geom id → leg index or -1, of length ``model.ngeom``."""
    n = data.ncon
    out = np.zeros(4, dtype=bool)
    if n == 0:
        return out
    geoms = data.contact.geom[:n].ravel()
    if lut is None:
        for leg in range(4):
            out[leg] = bool(np.any(geoms == foot_geom_ids[leg]))
        return out
    legs = lut[geoms]
    out[legs[legs >= 0]] = True
    return out


def contact_events(contact: np.ndarray, debounce: int) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Touchdown and lift-off tick indices per leg of a (n, 4) bool series (module docstring)."""
    contact = np.asarray(contact, dtype=bool)
    n = contact.shape[0]
    touchdowns, liftoffs = [], []
    for leg in range(contact.shape[1]):
        c = contact[:, leg].astype(np.int8)
        # Ticks with no contact in the ``debounce`` ticks before / after (windowed sums).
        cs = np.concatenate(([0], np.cumsum(c)))
        k = np.arange(n)
        lo = np.maximum(k - debounce, 0)
        none_before = (cs[k] - cs[lo]) == 0
        hi = np.minimum(k + debounce, n)
        none_after = (cs[hi] - cs[k]) == 0
        rise = np.zeros(n, dtype=bool)
        fall = np.zeros(n, dtype=bool)
        rise[1:] = (c[1:] == 1) & (c[:-1] == 0)
        fall[1:] = (c[1:] == 0) & (c[:-1] == 1)
        touchdowns.append(np.flatnonzero(rise & none_before & (k >= debounce)))
        liftoffs.append(np.flatnonzero(fall & none_after & (k + debounce <= n)))
    return touchdowns, liftoffs


def match_events(true_ticks: np.ndarray, detected_ticks: np.ndarray, window: int) -> tuple[np.ndarray, int]:
    """Delays (ticks, detected − true) of the true events matched one-to-one, in time order,
    to the nearest unused detected event within ``window``; and the number of detected
    events left unmatched."""
    used = np.zeros(len(detected_ticks), dtype=bool)
    delays = []
    for t in true_ticks:
        if len(detected_ticks) == 0:
            break
        d = detected_ticks - t
        cand = np.flatnonzero((np.abs(d) <= window) & ~used)
        if cand.size == 0:
            continue
        best = cand[np.argmin(np.abs(d[cand]))]
        used[best] = True
        delays.append(int(d[best]))
    return np.asarray(delays, dtype=float), int((~used).sum())


def _wrap_angle(a: np.ndarray) -> np.ndarray:
    """Angles wrapped to [−π, π)."""
    return np.remainder(a + np.pi, 2 * np.pi) - np.pi


class PerceptionRecorder:
    """Per-tick estimator and contact-detector errors against ground truth (module docstring).

    Call :meth:`record` once per locomotion tick, after the controller has processed the
    tick's reading and before the simulator steps (so truth and estimate refer to the
    same instant). ``model`` (the MjModel, optional) speeds up the contact look-up."""

    def __init__(
        self,
        foot_geom_ids,
        control_dt: float = 0.001,
        settle_s: float = 3.0,
        debounce_s: float = 0.02,
        match_window_s: float = 0.05,
        model=None,
    ):
        if not (control_dt > 0 and math.isfinite(control_dt)):
            raise ValueError(f"control_dt = {control_dt!r}: expected a positive number of seconds")
        for name, v in (
            ("settle_s", settle_s),
            ("debounce_s", debounce_s),
            ("match_window_s", match_window_s),
        ):
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"{name} = {v!r}: expected a non-negative number of seconds")
        self.foot_geom_ids = np.asarray(foot_geom_ids, dtype=int)
        if self.foot_geom_ids.shape != (4,):
            raise ValueError(f"foot_geom_ids = {foot_geom_ids!r}: expected four geom ids")
        self.control_dt = control_dt
        self.settle_s = settle_s
        self.debounce = max(1, round(debounce_s / control_dt))
        self.window = max(1, round(match_window_s / control_dt))
        self._lut = None
        if model is not None:
            self._lut = np.full(model.ngeom, -1, dtype=np.int64)
            self._lut[self.foot_geom_ids] = np.arange(4)
        self.reset()

    def reset(self) -> None:
        self._t: list[float] = []
        self._pose: list[np.ndarray] = []  # true qpos[0:7], qvel[0:3]
        self._est: list[np.ndarray] = []  # estimated position, velocity, rpy
        self._true: list[np.ndarray] = []
        self._det: list[np.ndarray] = []
        self._has_contact = True

    def record(self, time: float, data, estimate, contact_estimate=None) -> None:
        if estimate is None:
            return
        self._t.append(time)
        self._pose.append(np.concatenate((data.qpos[0:7], data.qvel[0:3])))
        self._est.append(np.concatenate((estimate.position, estimate.velocity, estimate.rpy)))
        self._true.append(true_foot_contacts(data, self.foot_geom_ids, self._lut))
        if contact_estimate is None:
            self._has_contact = False
            self._det.append(_NO_CONTACT)
        else:
            self._det.append(np.array(contact_estimate.contact, dtype=bool))

    def _errors(self) -> np.ndarray:
        """(n, 7): velocity error (3), height error, roll, pitch and yaw errors (rad)."""
        pose = np.asarray(self._pose)
        est = np.asarray(self._est)
        est_p, est_v, est_rpy = est[:, 0:3], est[:, 3:6], est[:, 6:9]
        w, x, y, z = pose[:, 3], pose[:, 4], pose[:, 5], pose[:, 6]
        roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
        pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
        yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
        return np.column_stack(
            (
                est_v - pose[:, 7:10],
                est_p[:, 2] - pose[:, 2],
                _wrap_angle(est_rpy[:, 0] - roll),
                _wrap_angle(est_rpy[:, 1] - pitch),
                _wrap_angle(est_rpy[:, 2] - yaw),
            )
        )

    def finish(self) -> dict:
        """The perception figures (module docstring); NaN where there is nothing to measure."""
        out = {k: float("nan") for k in PERCEPTION_KEYS}
        if not self._t:
            return out
        t = np.asarray(self._t)
        err = self._errors()
        steady = t >= self.settle_s
        out["yaw_drift_deg"] = math.degrees(err[-1, 6])
        if steady.sum() >= 1:
            e = err[steady]
            out["velocity_rmse_mps"] = float(np.sqrt(np.mean(np.sum(e[:, 0:3] ** 2, axis=1))))
            out["velocity_xy_rmse_mps"] = float(np.sqrt(np.mean(np.sum(e[:, 0:2] ** 2, axis=1))))
            out["height_rmse_m"] = float(np.sqrt(np.mean(e[:, 3] ** 2)))
            out["roll_rmse_deg"] = math.degrees(float(np.sqrt(np.mean(e[:, 4] ** 2))))
            out["pitch_rmse_deg"] = math.degrees(float(np.sqrt(np.mean(e[:, 5] ** 2))))
        if not self._has_contact or steady.sum() < 1:
            return out
        true = np.asarray(self._true)
        det = np.asarray(self._det)
        ts, ds = true[steady], det[steady]
        tp = int(np.sum(ts & ds))
        fp = int(np.sum(~ts & ds))
        fn = int(np.sum(ts & ~ds))
        out["contact_precision"] = tp / (tp + fp) if tp + fp else float("nan")
        out["contact_recall"] = tp / (tp + fn) if tp + fn else float("nan")
        out["contact_accuracy"] = float(np.mean(ts == ds))
        first = int(np.argmax(steady))
        t_td, t_lo = contact_events(true, self.debounce)
        d_td, d_lo = contact_events(det, self.debounce)
        ms = self.control_dt * 1e3
        for kind, tru, dets in (("touchdown", t_td, d_td), ("liftoff", t_lo, d_lo)):
            delays, false = [], 0
            n_true = 0
            for leg in range(4):
                tr = tru[leg][tru[leg] >= first]
                de = dets[leg][dets[leg] >= first]
                dl, fa = match_events(tr, de, self.window)
                delays.append(dl)
                false += fa
                n_true += len(tr)
            dl = np.concatenate(delays) if delays else np.zeros(0)
            out[f"{kind}_events"] = n_true
            out[f"{kind}_false"] = false
            if n_true:
                out[f"{kind}_detected"] = len(dl) / n_true
            if len(dl):
                out[f"{kind}_delay_ms"] = float(np.mean(dl) * ms)
                out[f"{kind}_delay_std_ms"] = float(np.std(dl) * ms)
        return out


__all__ = ["PERCEPTION_KEYS", "PerceptionRecorder", "contact_events", "match_events", "true_foot_contacts"]
