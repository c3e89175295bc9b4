"""The figures of a run's LCM log (``cheetah3 plot FILE [--out DIR]``): what people look at
when a controller misbehaves. One PNG each and an ``index.html`` that shows them:

* ``velocity.png``: estimated against true trunk velocity (world x, y, z);
* ``height_attitude.png``: estimated against true height, roll, pitch and yaw;
* ``contacts.png``: per leg, the scheduled, detected (the legs the controller treats as
  stance) and true contact, with the contact detector's early and late touchdowns (its
  counters, ``gait_state``) marked above;
* ``forces.png``: planned (``mpc_plan``) against realised (simulator) vertical and
  forward ground-reaction forces per leg;
* ``torques.png``: the twelve true joint torques against their limits;
* ``power.png``: the motors' battery power, their copper loss and mechanical power, and
  the energy drawn;
* ``command.png``: the command given to the controller against the true motion (forward
  and lateral velocity in the heading frame, yaw rate).
"""

from __future__ import annotations

import html
import os

import numpy as np

from cheetah3_gym.app import bus
from cheetah3_gym.app.replay import read_events, read_header
from cheetah3_gym.files import write_atomic

LEGS = ("FR", "FL", "HR", "HL")

FIGURES = (
    ("velocity.png", "Estimated against true trunk velocity"),
    ("height_attitude.png", "Estimated against true height and attitude"),
    ("contacts.png", "Contact timeline: scheduled, detected and true, per leg"),
    ("forces.png", "Planned against realised ground-reaction forces"),
    ("torques.png", "Joint torques against their limits"),
    ("power.png", "Battery power of the motors"),
    ("command.png", "The command against the motion"),
)


def load(path: str) -> tuple[dict, dict[str, dict[str, np.ndarray]]]:
    """The header and, per channel, its fields as arrays (``t``: time, s)."""
    head = read_header(path)
    rows: dict[str, list] = {}
    times: dict[str, list] = {}
    for e in read_events(path):
        cls = bus.CHANNELS.get(e.channel)
        if cls is None:
            continue
        rows.setdefault(e.channel, []).append(cls.decode(e.data))
        times.setdefault(e.channel, []).append(e.timestamp / 1e6)
    out: dict[str, dict[str, np.ndarray]] = {}
    for channel, msgs in rows.items():
        cls = bus.CHANNELS[channel]
        d = {"t": np.array(times[channel])}
        for name in cls.__slots__:
            d[name] = np.array([getattr(m, name) for m in msgs])
        out[channel] = d
    return head, out


def _rpy_deg(d):
    return np.degrees(np.unwrap(d["rpy"], axis=0))


def plot_log(path: str, out_dir: str) -> list[str]:
    """Write every figure of :data:`FIGURES` and ``index.html`` into ``out_dir`` (made if
    missing); the paths written."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from cheetah3_gym.plant.params import Cheetah3Params

    plt.rcParams["text.usetex"] = False
    head, ch = load(path)
    missing = [c for c in ("state_estimator", "ground_truth", "gait_state", "motor_power") if c not in ch]
    if missing:
        from cheetah3_gym.app.replay import LogError

        raise LogError(f"{path!r}: the log has no {missing[0]} events (expected a run of at least one tick)")
    os.makedirs(out_dir, exist_ok=True)
    est, tru, gait, powr = ch["state_estimator"], ch["ground_truth"], ch["gait_state"], ch["motor_power"]
    spec = head.get("spec") or {}
    task = head.get("task")  # an env episode's log (cheetah3_gym.app.record): its id, no speed
    if task:
        spec = task
    title = (
        (f"{task.get('id')} " if task else "")
        + f"{spec.get('controller')} {spec.get('gait')}"
        + ("" if spec.get("speed") is None else f" {spec.get('speed')} m/s")
        + f", seed {spec.get('seed')}"
        f" (cheetah3-gym {head.get('versions', {}).get('cheetah3-gym')})"
    )
    written = []

    def save(fig, name):
        fig.suptitle(title, fontsize=9)
        fig.tight_layout()
        p = os.path.join(out_dir, name)
        fig.savefig(p, dpi=110)
        plt.close(fig)
        written.append(p)

    # Velocity.
    fig, axes = plt.subplots(3, 1, figsize=(9, 6.5), sharex=True)
    for i, ax in enumerate(axes):
        ax.plot(tru["t"], tru["vWorld"][:, i], color="k", lw=1.0, label="true")
        ax.plot(est["t"], est["vWorld"][:, i], color="tab:orange", lw=0.8, label="estimate")
        ax.set_ylabel(f"v{'xyz'[i]} world (m/s)")
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper left", fontsize=8)
    axes[-1].set_xlabel("time (s)")
    save(fig, "velocity.png")

    # Height and attitude.
    fig, axes = plt.subplots(4, 1, figsize=(9, 8), sharex=True)
    axes[0].plot(tru["t"], tru["p"][:, 2], color="k", lw=1.0, label="true")
    axes[0].plot(est["t"], est["p"][:, 2], color="tab:orange", lw=0.8, label="estimate")
    axes[0].set_ylabel("height (m)")
    rt, re = _rpy_deg(tru), _rpy_deg(est)
    for i, name in enumerate(("roll", "pitch", "yaw")):
        ax = axes[i + 1]
        ax.plot(tru["t"], rt[:, i], color="k", lw=1.0)
        ax.plot(est["t"], re[:, i], color="tab:orange", lw=0.8)
        ax.set_ylabel(f"{name} (deg)")
    for ax in axes:
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper left", fontsize=8)
    axes[-1].set_xlabel("time (s)")
    save(fig, "height_attitude.png")

    # Contact timeline.
    t = gait["t"]
    sched, det = gait["scheduled_contact"].astype(bool), gait["control_contact"].astype(bool)
    true = np.zeros_like(sched)
    if len(tru["t"]) == len(t):
        true = tru["contact"].astype(bool)
    fig, ax = plt.subplots(figsize=(10, 4.8))
    rows = (("scheduled", sched, "tab:blue"), ("detected", det, "tab:green"), ("true", true, "0.3"))
    for leg in range(4):
        for r, (label, s, color) in enumerate(rows):
            y = (3 - leg) * 4 + (2 - r)
            ax.fill_between(
                t,
                y - 0.4,
                y + 0.4,
                where=s[:, leg],
                color=color,
                step="mid",
                lw=0,
                label=label if leg == 0 else None,
            )
    # The controller's own events (contact detection's counters, any leg), on a top row.
    for name, marker, color in (("early_touchdowns", "v", "tab:red"), ("late_touchdowns", "^", "tab:purple")):
        k = np.flatnonzero(np.diff(gait[name]) > 0) + 1
        ax.plot(
            t[k],
            np.full(len(k), 16.0),
            marker,
            color=color,
            ms=6,
            ls="none",
            label=f"{name.replace('_', ' ')[:-1]} ({len(k)})",
        )
    ax.set_yticks([(3 - leg) * 4 + 1 for leg in range(4)] + [16], [*LEGS, "events"])
    ax.set_xlabel("time (s)")
    ax.legend(loc="upper right", fontsize=7, ncol=5)
    ax.set_ylim(-1, 18)
    save(fig, "contacts.png")

    # Forces.
    fig, axes = plt.subplots(4, 1, figsize=(9, 8), sharex=True)
    plan = ch.get("mpc_plan")
    for leg, ax in enumerate(axes):
        ax.plot(tru["t"], tru["foot_f"][:, 3 * leg + 2], color="k", lw=0.8, label="realised Fz")
        ax.plot(tru["t"], tru["foot_f"][:, 3 * leg], color="0.6", lw=0.6, label="realised Fx")
        if plan is not None:
            ax.step(
                plan["t"],
                plan["forces"][:, 3 * leg + 2],
                where="post",
                color="tab:blue",
                lw=1.0,
                label="planned Fz",
            )
            ax.step(
                plan["t"],
                plan["forces"][:, 3 * leg],
                where="post",
                color="tab:cyan",
                lw=0.8,
                label="planned Fx",
            )
        ax.set_ylabel(f"{LEGS[leg]} (N)")
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper left", fontsize=7, ncol=4)
    axes[-1].set_xlabel("time (s)")
    save(fig, "forces.png")

    # Torques against limits.
    limits = Cheetah3Params().joint_max_torque
    fig, axes = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
    for j, (ax, name) in enumerate(zip(axes, ("ab/ad", "hip", "knee"), strict=True)):
        for leg in range(4):
            ax.plot(tru["t"], tru["tau"][:, 3 * leg + j], lw=0.7, label=LEGS[leg])
        for sgn in (1, -1):
            ax.axhline(sgn * limits[j], color="tab:red", ls="--", lw=1.0)
        ax.set_ylabel(f"{name} torque (N m)")
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper left", fontsize=7, ncol=4)
    axes[-1].set_xlabel("time (s)")
    save(fig, "torques.png")

    # Power.
    fig, axes = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    axes[0].plot(powr["t"], powr["battery_w"], color="k", lw=0.6, label="battery (motors)")
    axes[0].plot(powr["t"], powr["copper_w"].sum(axis=1), color="tab:red", lw=0.6, label="copper loss")
    axes[0].plot(powr["t"], powr["mechanical_w"].sum(axis=1), color="tab:blue", lw=0.6, label="mechanical")
    axes[0].set_ylabel("power (W)")
    axes[0].legend(loc="upper left", fontsize=7, ncol=3)
    axes[1].plot(powr["t"], powr["energy_j"], color="k")
    axes[1].set_ylabel("energy (J)")
    axes[1].set_xlabel("time (s)")
    for ax in axes:
        ax.grid(alpha=0.3)
    save(fig, "power.png")

    # Command against motion (heading frame of the true yaw).
    yaw = np.unwrap(tru["rpy"][:, 2])
    c, s = np.cos(yaw), np.sin(yaw)
    v = tru["vWorld"]
    v_head = np.column_stack((c * v[:, 0] + s * v[:, 1], -s * v[:, 0] + c * v[:, 1]))
    yaw_rate = np.gradient(yaw, tru["t"]) if len(yaw) > 1 else np.zeros_like(yaw)
    fig, axes = plt.subplots(3, 1, figsize=(9, 6.5), sharex=True)
    for i, (ax, name, motion) in enumerate(
        zip(
            axes,
            ("forward (m/s)", "lateral (m/s)", "yaw rate (rad/s)"),
            (v_head[:, 0], v_head[:, 1], yaw_rate),
            strict=True,
        )
    ):
        ax.plot(tru["t"], motion, color="k", lw=0.6, label="true")
        ax.plot(gait["t"], gait["command"][:, i], color="tab:green", lw=1.5, label="command")
        ax.set_ylabel(name)
        ax.grid(alpha=0.3)
    cmds = ch.get(bus.COMMAND_CHANNEL)
    if cmds is not None:
        for tc in cmds["t"]:
            for ax in axes:
                ax.axvline(tc, color="tab:purple", lw=0.8, ls=":")
    axes[0].legend(loc="upper left", fontsize=7)
    axes[-1].set_xlabel("time (s)")
    save(fig, "command.png")

    index = os.path.join(out_dir, "index.html")
    body = "\n".join(
        f'<h2>{html.escape(text)}</h2>\n<img src="{name}" alt="{html.escape(text)}">'
        for name, text in FIGURES
    )
    write_atomic(
        index,
        '<!doctype html>\n<meta charset="utf-8">\n'
        f"<title>{html.escape(os.path.basename(path))}</title>\n"
        "<style>body{font-family:sans-serif;max-width:1000px;margin:auto}img{max-width:100%}</style>\n"
        f"<h1>{html.escape(os.path.basename(path))}</h1>\n<p>{html.escape(title)}</p>\n{body}\n",
    )
    written.append(index)
    return written
