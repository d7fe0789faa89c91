"""Building the SAPIEN actors of a scenario: robot, tip camera, goal, obstacles.

The robot is a fixed-base articulation whose joints follow
``kinematics.chain_joint_kinds`` exactly, so ``chain_joint_angles`` is its
qpos. Its links are dynamic articulation links with gravity off: PhysX reports
their contacts with static obstacles (kinematic-vs-static pairs are not
reported), and since nothing drives them, a configuration is simply set with
``set_qpos`` before every picture or contact query.

Collision groups keep the robot from colliding with itself (neighbouring
capsules overlap at the joints by design) while it still meets obstacles.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import sapien
from sapien.wrapper.articulation_builder import LinkBuilder

from tendril.core.scenario import Box, Capsule, Goal, Obstacle, Room, Scenario, Sphere

from . import kinematics

# A PhysX revolute joint turns about its frame's x axis; these frames turn x onto
# the axis we want. Q_X_TO_Z is also the capsule orientation (capsules lie along x).
Q_X_TO_Y = [np.cos(np.pi / 4), 0.0, 0.0, np.sin(np.pi / 4)]  # Rz(+90 deg)
Q_X_TO_Z = [np.cos(np.pi / 4), 0.0, -np.sin(np.pi / 4), 0.0]  # Ry(-90 deg)

# shapes collide iff (A.g0 & B.g1) or (A.g1 & B.g0): robot meets obstacles, never itself
ROBOT_GROUPS = [0b10, 0b01, 0, 0]
OBSTACLE_GROUPS = [0b01, 0b10, 0, 0]

DUMMY_MASS = 1e-3  # zero-length links still need a mass for PhysX
ROBOT_RGB = (0.55, 0.55, 0.6)


@dataclass
class Robot:
    articulation: sapien.physx.PhysxArticulation
    body_links: list[sapien.physx.PhysxArticulationLinkComponent]  # links with a capsule
    tip: sapien.Entity


def build_robot(scene: sapien.Scene, scenario: Scenario) -> Robot:
    """The rigid-link chain of ``kinematics`` as a fixed-base articulation."""
    robot = scenario.robot
    k = robot.links_per_section
    builder = scene.create_articulation_builder()
    parent = builder.create_link_builder()
    parent.set_name("base")
    parent.set_mass_and_inertia(DUMMY_MASS, sapien.Pose(), [DUMMY_MASS] * 3)
    kinds = iter(kinematics.chain_joint_kinds(len(robot.sections), k))
    body_names = []
    for section in robot.sections:
        link_length = section.length_m / k
        for position in range(k + 2):  # twist, first bend, k - 1 inner bends, last bend
            link = builder.create_link_builder(parent)
            link.set_name(f"{section.name}.{position}")
            offset = link_length if position >= 2 else 0.0  # joints 2.. sit at the end of a link
            _revolute(link, next(kinds), offset)
            if 1 <= position <= k:
                _capsule(link, robot.radius_m, link_length)
                body_names.append(link.name)
            else:
                link.set_mass_and_inertia(DUMMY_MASS, sapien.Pose(), [DUMMY_MASS] * 3)
            parent = link
    tip = builder.create_link_builder(parent)
    tip.set_name("tip")
    _revolute(tip, next(kinds), 0.0)
    tip.set_mass_and_inertia(DUMMY_MASS, sapien.Pose(), [DUMMY_MASS] * 3)
    articulation = builder.build(fix_root_link=True)
    for link in articulation.links:
        link.disable_gravity = True
    body_links = [link for link in articulation.links if link.name in body_names]
    return Robot(articulation, body_links, articulation.links[-1].entity)


def mount_tip_camera(robot: Robot, scenario: Scenario) -> sapien.render.RenderCameraComponent:
    """An endoscope camera at the tip, looking along the backbone.

    A SAPIEN camera looks along its local +x with +z up. Mounted with Ry(-90 deg)
    it looks along the tip's z (the backbone tangent) with image "up" = -x of
    the tip frame (x is the side a positive bend at phi = 0 turns towards).
    So a positive bend moves the view "down" the image, and a planar robot
    whose tip points sideways to +x (S5, S9) sees the world's +z as "up".
    The tip frame does not depend on phi when the robot is straight, so
    neither does the image. The camera sits at the end cap.
    """
    spec = scenario.camera
    camera = sapien.render.RenderCameraComponent(spec.width, spec.height)
    camera.set_fovy(np.deg2rad(spec.fov_deg), compute_x=True)
    camera.near, camera.far = spec.near_m, spec.far_m
    robot.tip.add_component(camera)
    camera.set_local_pose(sapien.Pose([0.0, 0.0, scenario.robot.radius_m], Q_X_TO_Z))
    return camera


def add_goal(scene: sapien.Scene, goal: Goal, strength: float) -> sapien.Entity:
    """A visual-only emissive sphere: bright in a dark world, never an obstacle."""
    material = sapien.render.RenderMaterial(emission=[*goal.color_rgb, strength], base_color=[*goal.color_rgb, 1.0])
    body = sapien.render.RenderBodyComponent()
    body.attach(sapien.render.RenderShapeSphere(goal.radius_m, material))
    entity = sapien.Entity()
    entity.name = "goal"
    entity.add_component(body)
    entity.pose = sapien.Pose(list(goal.position_m))
    scene.add_entity(entity)
    return entity


def add_room(scene: sapien.Scene, room: Room) -> list[sapien.Entity]:
    """The room as thin visual boxes: emissive ceiling and upper walls, dark floor and lower walls.

    Emissive, not lit: the brightness of a view then depends on where it looks
    and on nothing else (no shading, no shadows of the robot).
    """
    w, t = room.half_width_m, 0.01
    sky = sapien.render.RenderMaterial(emission=[*room.sky_rgb, 1.0], base_color=[0.0, 0.0, 0.0, 1.0])
    dark = sapien.render.RenderMaterial(base_color=[*room.floor_rgb, 1.0])
    lower = (room.horizon_z_m - room.floor_z_m) / 2
    upper = (room.ceiling_z_m - room.horizon_z_m) / 2
    panels = [
        ("room.floor", [w, w, t], [0.0, 0.0, room.floor_z_m - t], dark),
        ("room.ceiling", [w, w, t], [0.0, 0.0, room.ceiling_z_m + t], sky),
    ]
    for side, (x, y) in enumerate([(1, 0), (-1, 0), (0, 1), (0, -1)]):
        half = [t, w, 0.0] if x else [w, t, 0.0]
        for name, height, centre, material in (("lower", lower, room.floor_z_m + lower, dark),
                                               ("upper", upper, room.horizon_z_m + upper, sky)):
            panels.append((f"room.wall{side}.{name}", [half[0], half[1], height], [x * (w + t), y * (w + t), centre],
                           material))
    entities = []
    for name, half_size, position, material in panels:
        body = sapien.render.RenderBodyComponent()
        body.attach(sapien.render.RenderShapeBox(np.array(half_size, np.float32), material))
        entity = sapien.Entity()
        entity.name = name
        entity.add_component(body)
        entity.pose = sapien.Pose(position)
        scene.add_entity(entity)
        entities.append(entity)
    return entities


def add_obstacle(scene: sapien.Scene, obstacle: Obstacle, name: str) -> sapien.Entity:
    """A static actor with the obstacle's collision shape and a matching visual."""
    builder = scene.create_actor_builder()
    builder.collision_groups = OBSTACLE_GROUPS
    colour = list(obstacle.color_rgb)
    pose = sapien.Pose(list(obstacle.position_m))
    if isinstance(obstacle, Box):
        builder.add_box_collision(half_size=list(obstacle.half_size_m))
        builder.add_box_visual(half_size=list(obstacle.half_size_m), material=colour)
    elif isinstance(obstacle, Sphere):
        builder.add_sphere_collision(radius=obstacle.radius_m)
        builder.add_sphere_visual(radius=obstacle.radius_m, material=colour)
    elif isinstance(obstacle, Capsule):
        builder.add_capsule_collision(radius=obstacle.radius_m, half_length=obstacle.half_length_m)
        builder.add_capsule_visual(radius=obstacle.radius_m, half_length=obstacle.half_length_m, material=colour)
        pose = sapien.Pose(list(obstacle.position_m), list(obstacle.quaternion_wxyz))
    else:
        raise TypeError(f"unknown obstacle {obstacle!r}")
    builder.set_initial_pose(pose)
    return builder.build_static(name)


def _revolute(link: LinkBuilder, kind: str, offset: float) -> None:
    axis = Q_X_TO_Z if kind == "twist" else Q_X_TO_Y
    link.set_joint_properties(
        "revolute_unwrapped", [[-np.inf, np.inf]], sapien.Pose([0.0, 0.0, offset], axis), sapien.Pose([0.0, 0.0, 0.0], axis)
    )


def _capsule(link: LinkBuilder, radius: float, length: float) -> None:
    """A capsule from the link's joint to the next one; the round caps overlap at joints."""
    pose = sapien.Pose([0.0, 0.0, length / 2], Q_X_TO_Z)
    link.collision_groups = ROBOT_GROUPS
    link.add_capsule_collision(pose, radius, length / 2)
    link.add_capsule_visual(pose, radius, length / 2, list(ROBOT_RGB))
