"""`tendril experiment calibrate`: what a candidate scene shows, state by state, and what it gives.

Renders every state (as `tendril snapshot` does), prints where each tip is and
looks, its I_avg and S_obj, and for the paper's planar lattice learns Table I
offline on those features for each seed, with the distance from the paper's
table in both readings (core/tables.py). This is how the shipped scenes were
chosen (docs/world.md): edit a scenario file, run this, look at the mosaic.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import numpy as np
import typer
from rich import box
from rich.console import Console
from rich.table import Table

from tendril.errors import InputError
from tendril.files import check_writable_dir, load_scenario, write_json


def view_direction(tip_pose: np.ndarray) -> str:
    """"up", "down" or "horizontal": where the camera (the tip's z axis) looks, within 45 degrees."""
    vertical = float(tip_pose[2, 2])
    return "up" if vertical > np.sqrt(0.5) else "down" if vertical < -np.sqrt(0.5) else "horizontal"


def calibrate(
    scenario: Annotated[str, typer.Option("--scenario", help="built-in scenario name or JSON file")],
    out: Annotated[Path, typer.Option("--out", help="folder for features.json, mosaic.png and calibration.json")],
    seeds: Annotated[list[int] | None, typer.Option(
        "--seed", help="seeds of the offline Table I (planar lattice only); repeat it")] = None,
) -> None:
    """Print S_obj and I_avg per state of a candidate scene; on the planar lattice, the offline Table I per seed."""
    check_writable_dir(out)
    from tendril.core.feature_table import FeatureTable, FeatureTableEnv
    from tendril.robot_sim.kinematics import chain_frames
    from tendril.robot_sim.scene import RenderingUnavailable
    from tendril.robot_sim.snapshot import write_snapshot

    from .table_protocol import run_table_protocol, seeds_summary

    console = Console()
    sc = load_scenario(scenario)
    lattice = sc.lattice()
    try:
        data = write_snapshot(sc, out)
    except RenderingUnavailable as exc:
        raise InputError(f"cannot render: {exc}") from None
    k = sc.robot.links_per_section  # the tip frame is the kinematics' own (TendrilScene.tip_pose): no second scene
    poses = [chain_frames(lattice.configuration(s), lattice.section_lengths, k)[-1] for s in range(lattice.n_states)]
    rows = [{"state": name, "looks": view_direction(pose), "tip_m": np.round(pose[:3, 3], 3).tolist(),
             "I_avg": i, "S_obj": s} for name, pose, i, s in zip(data["states"], poses, data["I_avg"], data["S_obj"])]
    table = Table(title=f"{sc.name}: what each state's camera sees", box=box.SIMPLE_HEAD)
    for column in ("state", "looks", "tip x, y, z (m)", "I_avg", "S_obj"):
        table.add_column(column, justify="left" if column in ("state", "looks") else "right")
    for row in rows:
        style = "bold" if row["S_obj"] > 0 else None
        table.add_row(row["state"], row["looks"], ", ".join(f"{v:.2f}" for v in row["tip_m"]),
                      f"{row['I_avg']:.3f}", f"{row['S_obj']:.3f}", style=style)
    console.print(table)
    looks = {d: [r["I_avg"] for r in rows if r["looks"] == d] for d in ("up", "horizontal", "down")}
    console.print("I_avg by view: " + "; ".join(f"{d} {min(v):.2f} to {max(v):.2f} ({len(v)})" for d, v in looks.items() if v))
    visible = [r["state"] for r in rows if r["S_obj"] > 0]
    console.print(f"the goal is seen from {len(visible)} states: {', '.join(visible) or 'none'}")
    report: dict = {"scenario": sc.name, "states": rows}
    if lattice.n_states == 15 and lattice.n_actions == 6:
        env = FeatureTableEnv(lattice, FeatureTable.model_validate(data), sc.virtual_state_indices())
        results = [run_table_protocol(lattice, env, sc.learning, seed) for seed in dict.fromkeys(seeds or [0, 7])]
        report["offline_table_one"] = summary = seeds_summary(lattice, results)
        for reading in ("scene", "memory"):
            d = summary["distance"][reading]
            console.print(f"offline Table I, {reading} reading: {', '.join(f'{v:.2f}' for v in d['per_seed'])} points "
                          f"from the paper (seeds {summary['seeds']})")
    write_json(out / "calibration.json", report)
    console.print(f"wrote {out / 'calibration.json'}, {out / 'features.json'} and {out / 'mosaic.png'}")
