"""The joystick operator who steers a blind robot back to the task's line.

The paper's experiments were driven by a person with a joystick who kept the robot on the
treadmill and the stairs; a blind robot cannot see its heading drift (the gyro bias) or a
rope's sideways shove, so without an operator it walks off the belt or the side of the
stairs. :func:`operator_command` is that person: from the true trunk pose, a proportional
correction toward heading 0, the line y = ``y_line`` and (if given) the point
x = ``x_target``. The corrections are part of ``command`` in the observation, like any
operator input; the true pose itself is not.
"""

from __future__ import annotations

import math

__all__ = ["DEFAULT_OPERATOR_CLIP", "operator_command"]

DEFAULT_OPERATOR_CLIP = (0.3, 0.3)
"""Largest operator correction: (m/s, rad/s)."""


def operator_command(
    qpos,
    vx: float,
    gain: float,
    clip: tuple[float, float] = DEFAULT_OPERATOR_CLIP,
    x_target: float | None = None,
    y_line: float = 0.0,
) -> tuple[float, float, float]:
    """The command (vx m/s, vy m/s, yaw rate rad/s): the forward command ``vx`` plus the
    operator's corrections from the trunk's true pose (``qpos``: position, then MuJoCo's
    w, x, y, z quaternion): gain ``gain`` (1/s) on each error, in the heading frame,
    clipped to ``clip`` (m/s, rad/s). ``gain`` 0: ``(vx, 0, 0)``.

    Called every tick: plain Python floats, the yaw as
    ``cheetah3_gym.plant.rotations.yaw_from_quaternion`` computes it and each clip as
    ``min(max(u, -m), m)`` gives it (ties and NaN included), written out inline."""
    k = gain
    if k <= 0.0:
        return (vx, 0.0, 0.0)
    x, y, _, w, qx, qy, qz = qpos[0:7].tolist()
    yaw = math.atan2(2 * (w * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz))
    ex = 0.0 if x_target is None else x_target - x
    ey = y_line - y
    c, s = math.cos(yaw), math.sin(yaw)
    vmax, wmax = clip
    u = k * (c * ex + s * ey)
    v = k * (-s * ex + c * ey)
    r = -k * yaw
    u = -vmax if -vmax > u else u
    v = -vmax if -vmax > v else v
    r = -wmax if -wmax > r else r
    return (
        vx + (vmax if vmax < u else u),
        vmax if vmax < v else v,
        wmax if wmax < r else r,
    )
