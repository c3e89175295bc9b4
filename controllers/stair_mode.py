"""Careful stair mode of the reference controller (Sec. IV-C): after a detected step,
walking commands are capped on a tilted ground plane; a base of ``LocomotionController``
over its state."""

from __future__ import annotations

import math


class StairMode:
    """When the stair mode applies and what command it leaves."""

    def _rough(self) -> bool:
        """Careful stair mode: a step was detected recently and the operator asks for a
        walking speed (up to ``rough_speed_gate``). A fast gait that trips the detector on
        flat ground (a bound's hard, early touchdowns) keeps its flat-ground settings."""
        if self.tick >= self._rough_until:
            return False
        vx, vy, _ = self.user_command
        return math.hypot(vx, vy) <= self.config.rough_speed_gate

    def _stair_command(self, rough: bool) -> tuple[float, float, float]:
        """The operator's (vx, vy, yaw rate), in careful stair mode (Sec. IV-C; ``rough``:
        this tick's :meth:`_rough`) with the speed of a walking command capped over
        detected steps on a tilted plane (the command filter ramps to it)."""
        cfg = self.config
        vx, vy, wz = self.user_command
        if rough and math.hypot(self.plane[1], self.plane[2]) > cfg.rough_speed_slope:
            v = math.hypot(vx, vy)
            if cfg.rough_speed_max < v <= cfg.rough_speed_gate:
                vx, vy = vx * cfg.rough_speed_max / v, vy * cfg.rough_speed_max / v
        return vx, vy, wz
