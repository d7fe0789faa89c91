"""A scenario's feature table and tip-camera mosaic, computed with the real renderer.

``write_snapshot`` is what ``tendril snapshot`` runs: the table feeds the
offline learner (``FeatureTableEnv``) so it can train without the simulator,
and the mosaic lets a person check at a glance which states see the goal
(Fig. 2 of the paper, for the planar lattice).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from tendril.core.feature_table import FeatureTable
from tendril.core.features import image_features
from tendril.core.lattice import OFF_LATTICE, Lattice
from tendril.core.scenario import Scenario
from tendril.files import write_json

from .scene import TendrilScene


def write_snapshot(scenario: Scenario, out_dir: Path) -> dict:
    """Write ``features.json`` and ``mosaic.png`` to ``out_dir``; returns the table as a dict."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    with TendrilScene(scenario, cache_images=False) as scene:
        images = state_images(scene)
        table = feature_table(scene, images)
    data = table.model_dump(mode="json")
    write_json(out_dir / "features.json", data)
    save_mosaic(scenario, images, table.S_obj, out_dir / "mosaic.png")
    return data


def state_images(scene: TendrilScene) -> list[np.ndarray]:
    """The tip camera's picture of every lattice state, in state order (the scene ends at the last)."""
    images = []
    for state in range(scene.lattice.n_states):
        scene.set_state(state)
        images.append(scene.render())
    return images


def feature_table(scene: TendrilScene, images: list[np.ndarray]) -> FeatureTable:
    """Features of every state's picture, and every move an obstacle blocks.

    ``blocked`` holds the moves refused for a collision and those refused by a
    virtual obstacle (a forbidden state or region), so that the table alone
    replays the scene's transitions offline.
    """
    lattice = scene.lattice
    features = [image_features(image, scene.scenario.segmentation) for image in images]
    blocked = [
        (state, action)
        for state in range(lattice.n_states)
        for action in range(lattice.n_actions)
        if (target := int(lattice.neighbours[state, action])) not in (OFF_LATTICE, state)
        and scene.check_transition(state, target) is not None
    ]
    return FeatureTable(
        states=lattice.state_names,
        I_avg=[f[0] for f in features],
        S_obj=[f[1] for f in features],
        blocked=blocked,
        source=f"SAPIEN render of scenario {scene.scenario.name!r}",
    )


def mosaic_grid(lattice: Lattice) -> tuple[int, int]:
    """(rows, columns): the first half of the DoFs index the rows, the rest the columns.

    States are numbered in C order, so state ``s`` sits at ``divmod(s, columns)``.
    For the planar lattice this is Table I's 3 x 5 (proximal rows, distal
    columns); for the spatial one 9 x 15.
    """
    half = len(lattice.shape) // 2
    return int(np.prod(lattice.shape[:half])), int(np.prod(lattice.shape[half:]))


def save_mosaic(scenario: Scenario, images: list[np.ndarray], s_obj: list[float], path: Path) -> None:
    """The tip views in the lattice grid, each titled with its state and S_obj; goal-seeing ones in orange."""
    lattice = scenario.lattice()
    rows, cols = mosaic_grid(lattice)
    half = len(lattice.shape) // 2
    tile = 1.5 if lattice.n_states <= 30 else 1.0
    fig = Figure(figsize=(cols * tile, rows * tile * 1.2))  # no pyplot: no GUI backend, no global state
    axes = fig.subplots(rows, cols, squeeze=False)
    for state, ax in enumerate(axes.flat):
        ax.imshow(images[state], interpolation="nearest")
        ax.set_xticks([])
        ax.set_yticks([])
        sees_goal = s_obj[state] > 0
        ax.set_title(
            f"{lattice.state_name(state)}  {s_obj[state]:.2f}",
            fontsize=7 if tile < 1.5 else 9,
            color="tab:orange" if sees_goal else "black",
            fontweight="bold" if sees_goal else "normal",
        )
        for spine in ax.spines.values():  # thin, so it hides no goal pixel at the image's edge
            spine.set_color("tab:orange" if sees_goal else "0.6")
            spine.set_linewidth(1.2 if sees_goal else 0.5)
        row, col = divmod(state, cols)
        coords = lattice.coords(state)
        if col == 0:
            ax.set_ylabel(_dof_label(scenario, lattice, coords, range(half)), fontsize=7)
        if row == rows - 1:
            ax.set_xlabel(_dof_label(scenario, lattice, coords, range(half, len(lattice.dofs))), fontsize=7)
    fig.suptitle(f"{scenario.name}: tip-camera views (title: state, S_obj)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def _dof_label(scenario: Scenario, lattice: Lattice, coords: tuple[int, ...], dofs: range) -> str:
    parts = []
    for d in dofs:
        dof = lattice.dofs[d]
        symbol = "" if dof.kind == "kappa" else "phi "
        parts.append(f"{scenario.robot.sections[dof.section].name} {symbol}{dof.values_deg[coords[d]]:g}°")
    return "\n".join(parts)
