"""Outside views of the simulated robot, for documentation (docs/scene_view.png).

To show the robot itself, an outside camera on +y looks towards -y (the
paper's view: +x on the viewer's left), with a directional light from the
camera's side added for the picture only and removed after, so the scene's
tip pictures are unaffected. Behind the robot are the room's far walls
(docs/world.md): bright above the horizon, dark below.

Also the tip views' centring cue: where in each picture the goal's pixels lie
(``centre_distances``), for the centring feature's offline tables.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import sapien
from matplotlib.figure import Figure

from tendril.core.feature_table import FeatureTable
from tendril.core.features import centre_distance
from tendril.core.scenario import Scenario

from .scene import TendrilScene
from .snapshot import feature_table, state_images

Q_LOOK_MINUS_Y = [np.cos(-np.pi / 4), 0.0, 0.0, np.sin(-np.pi / 4)]  # Rz(-90 deg): camera x -> -y, z stays up


def outside_view(
    scene: TendrilScene, state: int, distance_m: float = 2.5, size: tuple[int, int] = (640, 560), fov_deg: float = 40.0
) -> np.ndarray:
    """(H, W, 3) uint8 RGB picture of the whole robot at ``state`` from +y, lit."""
    engine = scene.engine_scene
    centre = _workspace_centre(scene)
    camera = engine.add_camera("outside", size[0], size[1], np.deg2rad(fov_deg), 0.05, 20.0)
    camera.entity.pose = sapien.Pose([centre[0], distance_m, centre[2]], Q_LOOK_MINUS_Y)
    light = engine.add_directional_light([-0.2, -1.0, -0.4], [4.0, 4.0, 4.0])
    previous = scene.state
    try:
        scene.set_state(state)
        engine.update_render()
        camera.take_picture()
        rgba = camera.get_picture("Color")
    finally:
        engine.remove_entity(light.entity)
        engine.remove_entity(camera.entity)
        scene.set_state(previous)
    return (np.clip(rgba[..., :3], 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)


def write_scene_view(scenario: Scenario, path: Path, states: Sequence[str] = ("S5", "S9", "S12")) -> None:
    """Side-by-side outside views of ``states`` (names), saved as a PNG."""
    with TendrilScene(scenario, cache_images=False) as scene:
        names = scene.lattice.state_names
        pictures = [outside_view(scene, names.index(name)) for name in states]
    fig = Figure(figsize=(3.6 * len(states), 3.6))
    for ax, name, picture in zip(fig.subplots(1, len(states), squeeze=False)[0], states, pictures):
        ax.imshow(picture)
        ax.set_title(f"{name}: {_describe(scenario, names.index(name))}", fontsize=9)
        ax.set_xticks([])
        ax.set_yticks([])
    fig.suptitle(f"{scenario.name}: robot and goal sphere seen from +y (+x to the left)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def centre_distances(scenario: Scenario, images: Sequence[np.ndarray]) -> list[float]:
    """C of each tip picture: its goal pixels' centroid (the pixels S_obj counts, by the scenario's
    segmentation) from the image centre, over the half-diagonal; 1 where no goal is seen."""
    return [centre_distance(image, scenario.segmentation) for image in images]


def rendered_feature_table(scenario: Scenario) -> FeatureTable:
    """The scene's feature table as ``tendril snapshot`` makes it, with every state's C added: what the
    robot service shows a learner with the centring feature, for the offline trainers."""
    with TendrilScene(scenario) as scene:
        images = state_images(scene)
        table = feature_table(scene, images)
    return table.model_copy(update={"C": centre_distances(scenario, images)})


def _workspace_centre(scene: TendrilScene) -> np.ndarray:
    """Midway between the base, the goal and the robot's reach, so all fit in the frame."""
    reach = scene.scenario.robot_length_m
    corners = np.array([[-reach, 0, 0], [reach, 0, reach], scene.scenario.goal.position_m])
    return (corners.min(axis=0) + corners.max(axis=0)) / 2


def _describe(scenario: Scenario, state: int) -> str:
    config = scenario.lattice().configuration(state)
    parts = []
    for section, (bend, phi) in zip(scenario.robot.sections, config):
        plane = f" phi {np.degrees(phi):.0f}°" if section.phi_deg is not None else ""
        parts.append(f"{section.name} {np.degrees(bend):.0f}°{plane}")
    return ", ".join(parts)
