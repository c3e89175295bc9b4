"""Analysis: the raw results of the plan's jobs to the report's numbers (JSON-ready): the
Fig. 5 power fits and CoT, the gait table (top speeds), commands, kicks, transitions, the
power budget and the stance-height sweep, stairs and rope pulls, the standing manoeuvres and
perception."""

from __future__ import annotations

import math
from dataclasses import asdict

import numpy as np

from cheetah3_gym.app.reproduce.experiments import force_capability
from cheetah3_gym.app.reproduce.settings import PAPER, Settings, transition_speed


def gait_table(results: dict, ladders: dict, seeds: int) -> dict:
    """Per gait: each rung (falls over seeds, steady speed, largest tilt, held or not, mean
    perception) and the top speed: the highest rung such that it and every rung below it
    were held (no fall on any seed, steady speed ≥ 85 % of the command)."""
    table = {}
    for gait, speeds in ladders.items():
        top, top_speed, rungs = None, float("nan"), []
        for v in speeds:
            recs = [results[f"ladder/{gait}/{v}/{seed}"] for seed in range(seeds)]
            fell = sum(bool(r["metrics"]["fell"] or r["metrics"]["diverged"]) for r in recs)
            speeds_ok = [
                r["steady_speed_mps"]
                for r in recs
                if r["steady_speed_mps"] is not None and math.isfinite(r["steady_speed_mps"])
            ]
            speed = float(np.mean(speeds_ok)) if speeds_ok else float("nan")
            tilt = float(max(r["metrics"]["max_tilt_deg"] for r in recs))
            held = fell == 0 and speed >= 0.85 * v
            rungs.append(
                {
                    "command_mps": v,
                    "falls": fell,
                    "seeds": len(recs),
                    "steady_speed_mps": speed,
                    "max_tilt_deg": tilt,
                    "held": held,
                    "perception": _mean_dicts([r["metrics"].get("perception", {}) for r in recs]),
                }
            )
            if held and all(x["held"] for x in rungs):
                top, top_speed = v, speed
        paper = PAPER.get(gait, (float("nan"), ""))[0]
        table[gait] = {"rungs": rungs, "top_command_mps": top, "top_speed_mps": top_speed, "paper_mps": paper}
    return table


def analyse(s: Settings, results: dict, params=None) -> dict:
    """The report's numbers from the raw results (JSON-ready)."""
    from cheetah3_gym.plant.params import GRAVITY, Cheetah3Params

    p = params or Cheetah3Params()
    mg = p.total_mass * GRAVITY
    out: dict = {"settings": _settings_dict(s), "wall_s": results.get("_wall_s")}
    # Fig. 5 --------------------------------------------------------------------------
    fig5 = {}
    for label, speeds in s.fig5.items():
        pts, falls, runs = [], 0, []
        for v in speeds:
            r = results[f"fig5/{label}/{v}"]
            fell = bool(r["metrics"]["fell"] or r["metrics"]["diverged"])
            falls += fell
            if not fell:
                pts += [(sp, pw, v) for sp, pw in r["points"] if sp > 0.05]
            runs.append(
                {
                    "command_mps": v,
                    "fell": fell,
                    "split": r["split"],
                    "perception": r["metrics"].get("perception", {}),
                }
            )
        arr = np.array([(a, b) for a, b, _ in pts]) if pts else np.zeros((0, 2))
        # A line through the points of one commanded speed only says how the speed wobbles.
        distinct = len({c for _, _, c in pts})
        fit = np.polyfit(arr[:, 0], arr[:, 1], 1).tolist() if distinct >= 2 else None
        cot = (arr[:, 1] / (mg * arr[:, 0])).tolist() if len(arr) else []
        best = int(np.argmin(cot)) if cot else None
        fig5[label] = {
            "points": [(a, b, c) for a, b, c in pts],
            "cot": cot,
            "fit_w": fit,
            "falls": falls,
            "runs": runs,
            "min_cot": float(cot[best]) if cot else float("nan"),
            "min_cot_point": list(pts[best]) if cot else None,
        }
    out["fig5"] = fig5
    # Power budget: standing (the kick experiment's stand before its push) and trotting.
    out["force"] = force_capability(p)
    # Gaits ---------------------------------------------------------------------------
    table = gait_table(results, s.ladders, s.seeds)
    out["gaits"] = table
    lat, yaw = results["command/lateral"], results["command/yaw"]
    out["commands"] = {
        "lateral": {
            "command": 1.0,
            "fell": lat["metrics"]["fell"],
            "steady_mps": lat["steady_speed_mps"],
            "rmse_mps": lat["metrics"]["velocity_rmse_mps"],
            "paper": PAPER["lateral_mps"][0],
        },
        "yaw": {
            "command": math.pi,
            "fell": yaw["metrics"]["fell"],
            "rmse_radps": yaw["metrics"]["yaw_rate_rmse_radps"],
            "paper": PAPER["yaw_rate_radps"][0],
            "steady_radps": yaw["steady_yaw_rate_radps"],
        },
    }
    kicks: dict = {}
    for key, r in results.items():
        if key.startswith("kick/"):
            label = key.split("/")[1]
            kicks.setdefault(label, []).append(r)
    out["kicks"] = {
        label: {
            "seeds": len(rs),
            "falls": sum(bool(r["metrics"]["fell"]) for r in rs),
            "peak_lateral_mps": float(np.mean([r["peak_lateral_after_mps"] for r in rs])),
            "max_tilt_deg": float(max(r["max_tilt_after_deg"] for r in rs)),
            "tracked": label.endswith("-tracked"),
        }
        for label, rs in kicks.items()
    }
    transitions: dict = {}
    for key, r in results.items():
        if key.startswith("transition/"):
            _, g1, g2 = key.split("/")
            transitions.setdefault(g1, {})[g2] = {
                "speed_mps": transition_speed(g1, g2),
                "fell": bool(r["metrics"]["fell"] or r["metrics"]["diverged"]),
                "max_tilt_after_deg": r["max_tilt_after_deg"],
            }
    out["transitions"] = {"gaits": list(s.transition_gaits), "matrix": transitions}
    stand = results.get("power/stand")
    trot = results.get(f"fig5/trot-mpc/{s.fig5['trot-mpc'][-1]}") if "trot-mpc" in s.fig5 else None
    out["power_budget"] = {
        "stand": stand["split"] if stand else None,
        "trot": trot["split"] if trot else None,
        "trot_speed_mps": s.fig5["trot-mpc"][-1] if trot else None,
    }
    # Stance-height sweep of the MPC trot's power (the motion of the tasks is the first) --
    sweep = {}
    for h in s.stance_heights:
        row = {}
        for v in s.stance_speeds:
            r = results[f"stance-height/{h}/{v}"]
            fell = bool(r["metrics"]["fell"] or r["metrics"]["diverged"])
            sp = r["steady_speed_mps"]
            # Battery power after settle_s: copper loss plus net mechanical power, per tick
            # (the terms of the 1 s points, without their window).
            split = r["split"]
            net = (
                np.sum(split["copper_w"])
                + np.sum(split["mech_positive_w"])
                + np.sum(split["mech_negative_w"])
            )
            power = float("nan") if fell else float(net)
            row[str(v)] = {
                "fell": fell,
                "power_w": power,
                "steady_speed_mps": sp,
                "cot": power / (mg * sp) if math.isfinite(power) and sp > 0.05 else float("nan"),
                "copper_w": float(np.sum(r["split"]["copper_w"])),
            }
        sweep[str(h)] = row
    out["stance_height"] = sweep
    # Stairs and rope pulls -------------------------------------------------------------
    for name in ("stairs", "rope-stairs"):
        recs = [results[k] for k in sorted(results) if k.startswith(name + "/")]
        out[name] = {
            "episodes": len(recs),
            "success": int(sum(bool(r["metrics"].get("success")) for r in recs)),
            "terminations": [r["metrics"].get("termination") for r in recs],
            "perception": _mean_dicts([r["perception"] for r in recs]),
            "pulls": [r["metrics"].get("pulls") for r in recs],
        }
    # Fig. 6b/6c: standing manoeuvres -------------------------------------------------
    out["stand_moves"] = {
        k.split("/", 1)[1]: {kk: v for kk, v in r.items() if kk != "frames"}
        for k, r in results.items()
        if k.startswith("posture/") and "fell" in r
    }
    # Perception per gait (the lowest rung of each ladder, the steadiest run) -----------
    perc = {}
    for gait in s.ladders:
        perc[gait] = table[gait]["rungs"][0]["perception"]
    perc["stairs"] = out["stairs"]["perception"]
    out["perception"] = perc
    return out


def _mean_dicts(dicts: list[dict]) -> dict:
    keys = set().union(*dicts) if dicts else set()
    out = {}
    for k in sorted(keys):
        vals = [float(d[k]) for d in dicts if d.get(k) is not None and math.isfinite(float(d[k]))]
        out[k] = float(np.mean(vals)) if vals else float("nan")
    return out


def _settings_dict(s: Settings) -> dict:
    d = asdict(s)
    d["fig5"] = {k: list(v) for k, v in s.fig5.items()}
    d["ladders"] = {k: list(v) for k, v in s.ladders.items()}
    return d
