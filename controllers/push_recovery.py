"""Push recovery of the reference controller (``LocomotionConfig.step_to_recover`` and
``walking_push_speed``): a base of ``LocomotionController`` over its state."""

from __future__ import annotations

import math

from cheetah3_gym.controllers.estimation import StateEstimate
from cheetah3_gym.controllers.gait import GAITS


class PushRecovery:
    """Event-based reaction to pushes: standing, step out of them (capture-point footholds,
    eq. 6); walking, re-anchor the reference at the robot's motion."""

    def _walking_push(self, dv: float, est: StateEstimate) -> None:
        """Walking (``walking_push_speed`` > 0): while the body moves faster than that
        relative to the reference (``dv``, m/s in xy), re-anchor the reference at the
        robot's motion; each such push is counted once."""
        if dv > self.config.walking_push_speed:
            if not self._tracking_push:
                self.diagnostics.push_recoveries += 1
            self._tracking_push = True
            self.command_filter.track(est.velocity, est.rpy[2], est.position)
        else:
            self._tracking_push = False

    def _push_recovery(self, est: StateEstimate, ref) -> None:
        """Event-based reaction to pushes while standing (see ``step_to_recover``)."""
        cfg = self.config
        if not GAITS[self.requested_gait].is_standing:
            if cfg.walking_push_speed > 0.0:
                dv = math.hypot(
                    est.velocity[0] - ref.velocity_world[0], est.velocity[1] - ref.velocity_world[1]
                )
                self._walking_push(dv, est)
            return
        if not cfg.step_to_recover:
            return
        dv = math.hypot(est.velocity[0] - ref.velocity_world[0], est.velocity[1] - ref.velocity_world[1])
        if self.limb is not None:
            return  # the manoeuvre's CoM shift is not a push
        tilt = max(abs(est.rpy[0] - self._posture_eff[0]), abs(est.rpy[1] - self._posture_eff[1]))
        if not self.recovering:
            if dv > cfg.recover_speed or tilt > cfg.recover_tilt:
                self.recovering = True
                self._slow_ticks = 0
                self.diagnostics.push_recoveries += 1
                self.gait.set_gait(cfg.recover_gait, transition_time=0.0)
                self.mpc = self._mpc_for(cfg.recover_gait)
                self._plan = None
                # Go with the push: the reference starts at the current velocity and
                # ramps down within the command filter's acceleration limit (a hard stop
                # would tip the robot over its feet).
                self.command_filter.track(est.velocity, est.rpy[2], est.position)
            return
        if dv > cfg.recover_speed:
            # Still being pushed (or not yet caught): keep going with it.
            self.command_filter.track(est.velocity, est.rpy[2], est.position)
        self._slow_ticks = self._slow_ticks + 1 if dv < 0.3 * cfg.recover_speed and tilt < 0.05 else 0
        if self._slow_ticks * self.dt >= cfg.recover_settle:
            self.recovering = False
            self.gait.set_gait(self.requested_gait, transition_time=0.0)
            self.mpc = self._mpc_for(self.requested_gait)
