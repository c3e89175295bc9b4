"""Tick observers for measurements (``Cheetah3Env.add_tick_observer``): nothing here
changes the run."""

from __future__ import annotations

__all__ = ["record_perception"]


def record_perception(env, settle_s: float):
    """A :class:`cheetah3_gym.plant.perception.PerceptionRecorder` fed after every tick of
    ``env``'s reference stack for the current episode (call it after ``reset()``): the
    stack's estimate and its contact detector's ŝ against the simulator's truth, counted
    from ``settle_s`` s. ``recorder.finish()`` gives the summary."""
    from cheetah3_gym.plant.perception import PerceptionRecorder

    base = env.unwrapped
    sim = base.sim
    stack = base.controller
    rec = PerceptionRecorder(sim.foot_geom_ids, sim.control_dt, settle_s=settle_s, model=sim.model)

    def observe(reading, out) -> None:
        rec.record(reading.time, sim.data, out.estimate, stack.contact_estimate)

    base.add_tick_observer(observe)
    return rec
