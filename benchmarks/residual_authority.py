"""How much a residual mode can move the robot: the response to a constant action.

    python benchmarks/residual_authority.py [--speed 1.0] [--hold-steps 25] [--seed 0]

For each residual mode and a few action directions, the flat-ground trot at ``--speed``
runs from the same reset with a zero action for 2 s, then holds the action for
``--hold-steps`` env steps (50 Hz) and once more with a zero action; the table gives the
difference of the trunk's state (ground truth: position, forward and lateral velocity, yaw
rate) after the hold, per unit of action. A residual whose effect the reference controller
cancels (the MPC replans every 30 ms from the estimated state, so a force added to its plan
is a disturbance it rejects) has little authority, and a policy gradient on it sees mostly
noise: this is the measurement behind ``training/RESULTS.md``'s explanation of why the
``forces`` residual stayed small. Sensor noise is off, so the difference is the action's
alone (the trajectories are deterministic).
"""

from __future__ import annotations

import argparse
import platform

import gymnasium as gym
import numpy as np

import cheetah3_gym  # noqa: F401  (registers the ids)

#: (mode, label, action): a unit action along one physical direction on every leg.
DIRECTIONS = [
    ("forces", "+x force on every stance foot (30 N)", {0: 1, 3: 1, 6: 1, 9: 1}),
    ("forces", "+y force on every stance foot (30 N)", {1: 1, 4: 1, 7: 1, 10: 1}),
    ("forces", "+z force on every stance foot (60 N)", {2: 1, 5: 1, 8: 1, 11: 1}),
    ("footholds", "+x foothold of every leg (8 cm)", {0: 1, 2: 1, 4: 1, 6: 1}),
    ("footholds", "+y foothold of every leg (8 cm)", {1: 1, 3: 1, 5: 1, 7: 1}),
    ("gait_timing", "shorter swings on every leg (-10 %)", {4: -1, 5: -1, 6: -1, 7: -1}),
    ("gait_timing", "front legs' touchdown later (+5 % cycle)", {0: 1, 1: 1}),
]
FIELDS = ("x_position", "y_position", "z_position", "x_velocity", "y_velocity", "yaw_rate")


def run(mode: str, action: np.ndarray, speed: float, hold: int, seed: int) -> np.ndarray:
    env = gym.make("cheetah3_gym:Cheetah3/Flat-v0", residual=mode, speed=speed, sensor_noise=False)
    env.reset(seed=seed)
    zero = np.zeros(12, dtype=np.float32)
    for _ in range(100):  # 2 s: stand, ramp, steady trot
        env.step(zero)
    for _ in range(hold):
        _, _, term, trunc, info = env.step(action)
        if term or trunc:
            break
    env.close()
    return np.array([info[k] for k in FIELDS]), bool(info.get("fell"))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--speed", type=float, default=1.0)
    ap.add_argument("--hold-steps", type=int, default=25)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    import mujoco

    print(f"python {platform.python_version()}, mujoco {mujoco.__version__}, numpy {np.__version__}")
    hold_s = args.hold_steps / 50
    print(f"flat trot at {args.speed} m/s, action held {args.hold_steps} steps ({hold_s:.2f} s)")
    print(f"{'mode':12s} {'direction':42s} " + " ".join(f"{k:>11s}" for k in FIELDS) + "  fell")
    base = {}
    for mode, label, entries in DIRECTIONS:
        if mode not in base:
            base[mode] = run(mode, np.zeros(12, np.float32), args.speed, args.hold_steps, args.seed)[0]
        a = np.zeros(12, dtype=np.float32)
        for i, v in entries.items():
            a[i] = v
        state, fell = run(mode, a, args.speed, args.hold_steps, args.seed)
        d = state - base[mode]
        print(f"{mode:12s} {label:42s} " + " ".join(f"{x:11.4f}" for x in d) + f"  {fell}")
    print("(differences from the zero action after the hold: m, m, m, m/s, m/s, rad/s)")


if __name__ == "__main__":
    main()
