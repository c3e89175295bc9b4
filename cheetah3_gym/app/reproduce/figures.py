"""The report's figures (matplotlib, PNG): one function per figure, each drawing from the
analysis (and, for the frame strips, the raw results) and returning the figure."""

from __future__ import annotations

import math
import os

import numpy as np

from cheetah3_gym.app.reproduce.settings import FIG6B_POSES, PAPER


def write_figures(a: dict, results: dict, figdir: str) -> list[str]:
    """Draw every figure of :data:`FIGURES` into ``figdir``; their file names, in order."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    os.makedirs(figdir, exist_ok=True)
    written = []
    for name, draw in _DRAW:
        fig = draw(plt, a, results)
        fig.savefig(os.path.join(figdir, name), dpi=80)
        plt.close(fig)
        written.append(name)
    return written


def _fig5(plt, a: dict, results: dict):
    """Fig. 5: power and CoT against speed."""
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 4))
    colours = {
        "trot-qp": "tab:blue",
        "trot-mpc": "tab:orange",
        "bound-mpc": "tab:green",
        "pace-mpc": "tab:red",
    }
    for label, f in a["fig5"].items():
        pts = np.array([(x, y) for x, y, _ in f["points"]]) if f["points"] else np.zeros((0, 2))
        c = colours.get(label, None)
        if len(pts):
            ax1.scatter(pts[:, 0], pts[:, 1], s=10, color=c, label=label)
            ax2.scatter(pts[:, 0], f["cot"], s=10, color=c, label=label)
        if f["fit_w"] is not None and len(pts):
            xs = np.linspace(pts[:, 0].min(), pts[:, 0].max(), 10)
            ax1.plot(xs, np.polyval(f["fit_w"], xs), color=c)
    ax2.axhline(PAPER["lowest_cot_trot"][0], color="k", ls="--", lw=1, label="paper: lowest trot CoT 0.45")
    ax1.set(xlabel="speed, m/s", ylabel="battery power, W", title="power (1 s averages, linear fits)")
    ax2.set(xlabel="speed, m/s", ylabel="CoT = P / (m g v)", title="cost of transport")
    ax1.legend(fontsize=7)
    ax2.legend(fontsize=7)
    fig.tight_layout()
    return fig


def _force_capability(plt, a: dict, results: dict):
    """Sec. II-B: force capability against leg extension."""
    fc = a["force"]
    fig, ax = plt.subplots(figsize=(5, 3.5))
    ax.plot(np.array(fc["extension"]) * 100, fc["force_n"], label="simulated leg (Jᵀ f ≤ τ_max)")
    ax.scatter(
        [30, 70],
        [PAPER["force_min_extension_n"][0], PAPER["force_70pct_extension_n"][0]],
        color="k",
        marker="v",
        label="paper: over 700 N / over 1000 N",
    )
    ax.axhline(fc["body_weight_n"], color="grey", ls=":", label="body weight")
    ax.set(xlabel="leg extension, % of l1 + l2", ylabel="vertical force capability, N", ylim=(0, 3000))
    ax.legend(fontsize=7)
    fig.tight_layout()
    return fig


def _power_budget(plt, a: dict, results: dict):
    """Where the battery power goes, standing and trotting, per joint kind."""
    fig, ax = plt.subplots(figsize=(6, 3.5))
    kinds = ["abad", "hip", "knee"]
    pb = a["power_budget"]
    width = 0.35
    for i, (name, split) in enumerate(
        (("stand", pb["stand"]), (f"trot {pb['trot_speed_mps']} m/s", pb["trot"]))
    ):
        if split is None:
            continue
        x = np.arange(3) + i * width
        ax.bar(x, split["copper_w"], width, label=f"{name}: copper loss", alpha=0.8)
        ax.bar(
            x,
            split["mech_positive_w"],
            width,
            bottom=split["copper_w"],
            label=f"{name}: positive mech.",
            alpha=0.5,
            hatch="//",
        )
    ax.set_xticks(np.arange(3) + width / 2, kinds)
    ax.set(ylabel="W, four legs", title="where the battery power goes")
    ax.legend(fontsize=7)
    fig.tight_layout()
    return fig


def _stance_height(plt, a: dict, results: dict):
    """The MPC trot's CoT against speed, per trunk height."""
    sh = a.get("stance_height") or {}
    fig, ax = plt.subplots(figsize=(6, 3.5))
    for h, row in sh.items():
        vs = [float(v) for v in row if not row[v]["fell"]]
        ax.plot(vs, [row[str(v)]["cot"] for v in vs], "o-", label=f"trunk {float(h):.2f} m")
    ax.axhline(PAPER["lowest_cot_trot"][0], color="k", ls="--", label="paper: lowest trot CoT 0.45")
    ax.set(xlabel="speed, m/s", ylabel="CoT", title="MPC trot: CoT against stance height")
    ax.legend(fontsize=7)
    fig.tight_layout()
    return fig


def _gait_speeds(plt, a: dict, results: dict):
    """Each gait's simulated top speed beside the MPC paper's."""
    fig, ax = plt.subplots(figsize=(6, 3.5))
    names = list(a["gaits"])
    sim_v = [a["gaits"][g]["top_speed_mps"] if a["gaits"][g]["top_command_mps"] else 0.0 for g in names]
    paper_v = [a["gaits"][g]["paper_mps"] for g in names]
    x = np.arange(len(names))
    ax.bar(x - 0.2, sim_v, 0.4, label="simulated top speed")
    ax.bar(x + 0.2, [v if math.isfinite(v) else 0.0 for v in paper_v], 0.4, label="MPC paper (hardware)")
    ax.set_xticks(x, names, fontsize=8)
    ax.set(ylabel="m/s")
    ax.legend(fontsize=7)
    fig.tight_layout()
    return fig


def _stairs_strip(plt, a: dict, results: dict):
    """Frames of the blind stairs, seed 0."""
    stairs0 = results.get("stairs/0", {}).get("frames") or []
    return _strip(plt, stairs0, "blind stairs, seed 0 (every 2 s)")


def _postures(plt, a: dict, results: dict):
    """Fig. 6a, 6b: knees backward while trotting; the trunk yawed over planted feet."""
    post = (results.get("posture/knees-backward", {}).get("frames") or [])[:1] + (
        results.get("posture/yaw", {}).get("frames") or []
    )[:1]
    return _strip(plt, post, "knees backward, trotting 1 m/s | trunk yawed over planted feet")


def _limb_motion(plt, a: dict, results: dict):
    """Fig. 6c: the leg above the body; Fig. 6b: the commanded poses."""
    limb = (results.get("posture/legs-above", {}).get("frames") or [])[:4]
    poses = [(results.get(f"posture/{n}", {}).get("frames") or [None])[0] for n in FIG6B_POSES]
    return _strip(
        plt,
        limb + [p for p in poses if p is not None],
        "front-right leg forward, straight up above the trunk, knee backward, knee forward "
        "(Fig. 6c) | roll 0.4 rad, pitch 0.35 rad lowered 8 cm (Fig. 6b)",
    )


def _perception(plt, a: dict, results: dict):
    """Sec. III-A, III-H: the estimator and the contact detector against truth, per run."""
    perc = a["perception"]
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 3.5))
    names = list(perc)
    x = np.arange(len(names))
    ax1.bar(x - 0.2, [_nz(perc[n].get("velocity_rmse_mps")) for n in names], 0.4, label="velocity RMSE, m/s")
    ax1.bar(x + 0.2, [_nz(perc[n].get("height_rmse_m")) * 10 for n in names], 0.4, label="height RMSE, dm")
    ax1.set_xticks(x, names, fontsize=8)
    ax1.legend(fontsize=7)
    ax1.set(title="state estimator against truth")
    ax2.bar(x - 0.2, [_nz(perc[n].get("contact_precision")) for n in names], 0.4, label="precision")
    ax2.bar(x + 0.2, [_nz(perc[n].get("contact_recall")) for n in names], 0.4, label="recall")
    ax2.set_xticks(x, names, fontsize=8)
    ax2.set(ylim=(0.5, 1.0), title="contact detection against true contacts")
    ax2.legend(fontsize=7)
    fig.tight_layout()
    return fig


def _nz(v) -> float:
    return 0.0 if v is None or not math.isfinite(float(v)) else float(v)


def _strip(plt, frames, title):
    """Rendered frames side by side under ``title`` ("no frames rendered" if none)."""
    n = max(len(frames), 1)
    fig, axes = plt.subplots(1, n, figsize=(3.2 * n, 2.6))
    axes = np.atleast_1d(axes)
    for ax in axes:
        ax.axis("off")
    if not frames:
        axes[0].text(0.5, 0.5, "no frames rendered", ha="center", va="center")
    for ax, img in zip(axes, frames, strict=False):
        ax.imshow(img)
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    return fig


#: (file name, drawing function) of every figure, in the report's order.
_DRAW = (
    ("fig5_power_cot.png", _fig5),
    ("force_capability.png", _force_capability),
    ("power_budget.png", _power_budget),
    ("stance_height.png", _stance_height),
    ("gait_speeds.png", _gait_speeds),
    ("stairs_strip.png", _stairs_strip),
    ("postures.png", _postures),
    ("limb_motion.png", _limb_motion),
    ("perception.png", _perception),
)

#: The figures' file names (``DIR/figures/NAME``), in the report's order.
FIGURES = tuple(name for name, _ in _DRAW)
