"""Standing manoeuvres of the reference controller (paper Fig. 6b, 6c;
``controllers.limb``): body poses and limb motions, a base of ``LocomotionController``
over its state."""

from __future__ import annotations

import numpy as np

from cheetah3_gym.controllers.gait import GAITS
from cheetah3_gym.controllers.limb import BodyPose, LimbMotion, LimbMotionRun


class StandingManoeuvres:
    """Body pose offsets and limb motions of a standing robot."""

    # Standing manoeuvres (paper Fig. 6b, 6c; ``controllers.limb``) --------------------
    def set_body_pose(self, roll: float = 0.0, pitch: float = 0.0, height: float = 0.0, **rates) -> None:
        """Offsets of the standing posture (Fig. 6b): roll and pitch (rad) added to the
        desired orientation and ``height`` (m) to the desired CoM height, approached at
        :class:`~controllers.limb.BodyPose`'s rates. Only in a standing gait (a walking
        gait's posture is the terrain's, eq. 16–18); a later switch to a walking gait returns
        the offsets to zero."""
        pose = BodyPose(roll, pitch, height, **rates)
        if not GAITS[self.requested_gait].is_standing:
            raise ValueError(
                f"gait = {self.requested_gait!r}: a body pose needs a standing gait "
                f"(one of {sorted(n for n, g in GAITS.items() if g.is_standing)})"
            )
        self.body_pose = pose
        self._pose_active = True

    def start_limb_motion(self, motion: LimbMotion) -> None:
        """Begin ``motion`` now (Fig. 6c): its leg leaves the contact set after the CoM shift,
        follows the waypoints and comes back (see ``controllers.limb``). Needs a standing
        gait, no other limb motion and no push recovery running, and a first tick done."""
        if not isinstance(motion, LimbMotion):
            raise ValueError(f"motion = {motion!r}: expected a controllers.limb.LimbMotion")
        if not GAITS[self.requested_gait].is_standing:
            raise ValueError(f"gait = {self.requested_gait!r}: a limb motion needs a standing gait")
        if self.limb is not None:
            raise ValueError(f"a limb motion of leg {self.limb.motion.leg} is already running")
        if self.recovering:
            raise ValueError("a push recovery is running: start the limb motion after it")
        if self.estimate is None:
            raise ValueError("no tick has run yet: step the controller once before a limb motion")
        i = motion.leg_index
        self.limb = LimbMotionRun(motion, self.stand_angles.reshape(4, 3)[i], self.dt)
        self._plan = None
        self.contact.set_enabled(self._use_events())

    def _limb_tick(self, q) -> None:
        """Advance the limb motion one tick, or end it."""
        limb = self.limb
        g = self.gait
        limb.advance(np.asarray(q, dtype=float).reshape(4, 3)[limb.leg], g.phase, g.scheduled_contact)
        if limb.done:
            self.limb = None
            self._plan = None  # the MPC (if configured) re-plans from the three-leg stand
            self._limb_control[:] = True
            self.contact.set_enabled(self._use_events())
            return
        self._limb_control[:] = True
        self._limb_control[limb.leg] = limb.in_stance
        if limb.in_stance:
            self._limb_foothold[:] = self.touchdown_positions[limb.leg]
        else:  # the contact events took the free foot as planted: keep its last foothold
            self.touchdown_positions[limb.leg] = self._limb_foothold
