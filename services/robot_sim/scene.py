"""The simulated Tendril: a SAPIEN 3 scene the robot service drives state by state.

One ``TendrilScene`` owns one ``sapien.Scene`` (its own PhysX and render
systems), so several robots can live in one process. Images come from the
tip camera; transitions are checked against forbidden states and regions
(virtual obstacles, in numpy on the analytic backbone) and against the
physical obstacles (contacts reported by PhysX for the simulated links at
intermediate configurations along the move).
"""

from __future__ import annotations

import math

import numpy as np
import sapien

from tendril.core.lattice import OFF_LATTICE
from tendril.core.motion import Outcome, allowed_landings, resolve_move
from tendril.core.scenario import Motion, Obstacle, Scenario

from . import kinematics, world

SWEEP_STEP_M = 0.02  # no backbone point moves further than this between two checked configurations


class RenderingUnavailable(RuntimeError):
    """SAPIEN found no Vulkan device to render with."""


class TendrilScene:
    """A scenario's robot, goal and obstacles in SAPIEN, posed at one lattice state."""

    def __init__(self, scenario: Scenario, cache_images: bool = True, sweep_step_m: float = SWEEP_STEP_M):
        self.scenario = scenario
        self.lattice = scenario.lattice()
        self.cache_images = cache_images
        self.sweep_step_m = sweep_step_m
        try:
            self._scene = sapien.Scene()
        except RuntimeError as exc:  # SAPIEN says only "failed to find a rendering device"
            raise RenderingUnavailable(
                f"no Vulkan device ({exc}): run scripts/setup.sh (installs Mesa lavapipe, the CPU Vulkan driver);"
                " if it is installed, try VK_ICD_FILENAMES=/usr/share/vulkan/icd.d/lvp_icd.json"
            ) from exc
        self._scene.set_ambient_light(list(scenario.world.ambient_rgb))
        self._robot = world.build_robot(self._scene, scenario)
        self._body_links = set(self._robot.body_links)
        self._camera = world.mount_tip_camera(self._robot, scenario)
        self._goal = world.add_goal(self._scene, scenario.goal, scenario.world.goal_light)
        self._room = [] if scenario.world.room is None else world.add_room(self._scene, scenario.world.room)
        self._obstacles = [self._add_obstacle_actor(o) for o in scenario.obstacles]
        self._forbidden = set(scenario.virtual_state_indices())
        self._images: dict[int, np.ndarray] = {}
        straight = [s for s in range(self.lattice.n_states) if all(b == 0 for b, _ in self.lattice.configuration(s))]
        self.state = straight[0] if straight else 0
        self._pose_robot(self.lattice.configuration(self.state))

    # --- state and pictures -------------------------------------------------

    def set_state(self, state: int) -> None:
        """Teleport to ``state``, no checks."""
        self.lattice.coords(state)  # raises on a state outside the lattice
        self.state = int(state)
        self._pose_robot(self.lattice.configuration(self.state))

    def render(self) -> np.ndarray:
        """(H, W, 3) uint8 RGB picture of the tip camera at the current state.

        With ``cache_images`` each state is rendered once: the scene only
        changes through the methods below, and each of them drops the cache.
        """
        cached = self._images.get(self.state) if self.cache_images else None
        if cached is not None:
            return cached.copy()
        self._scene.update_render()
        self._camera.take_picture()
        rgba = self._camera.get_picture("Color")
        image = (np.clip(rgba[..., :3], 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)
        if self.cache_images:
            self._images[self.state] = image
        return image.copy()

    def tip_pose(self, state: int) -> np.ndarray:
        """World pose (4x4) of the simulated chain's tip frame; z is the viewing direction."""
        return kinematics.chain_frames(self.lattice.configuration(state), self.lattice.section_lengths, self._k)[-1]

    # --- transitions ----------------------------------------------------------

    def step(self, action: int) -> tuple[bool, str | None]:
        """Move one lattice step if allowed: (valid, why not: "limit", "virtual" or "collision").

        A stay action is a valid no-op; a refused move leaves the robot where it is.
        """
        here = self.state
        target = int(self.lattice.neighbours[here, action])
        if target == OFF_LATTICE:
            return False, "limit"
        if target != here:
            verdict = self.check_transition(here, target)
            if verdict is not None:
                return False, verdict
            self.set_state(target)
        return True, None

    def move(self, action: int, uniforms: tuple[float, float] | None) -> tuple[bool, str | None, Outcome | None, int | None]:
        """``step`` under the scenario's motion model: (valid, why not, outcome, commanded target).

        The outcome and target are None unless the motion model is on and the
        action is an allowed move; ``uniforms`` (core/motion.py) decide it, and
        without them (duration only) every allowed move is "reached".
        """
        here = self.state
        valid, reason = self.step(action)
        target = self.state
        if not valid or target == here or self.scenario.motion == Motion():
            return valid, reason, None, None
        if uniforms is None or not self.scenario.motion.uncertain:
            return True, None, "reached", target
        reached, outcome = resolve_move(self.scenario.motion, uniforms, here, target, self.slip_landings(here, target))
        if reached != target:
            self.set_state(reached)
        return True, None, outcome, target

    def slip_landings(self, here: int, target: int) -> list[int]:
        """Where a slip of the move from ``here`` to ``target`` may land: the target's neighbours
        (core/motion.py) that the robot may move into from the target, obstacles checked."""
        return allowed_landings(self.lattice, here, target,
                                lambda _action, state: self.check_transition(target, state) is None)

    def forbidden(self, state: int) -> bool:
        """Whether a virtual obstacle forbids being in ``state`` (a forbidden state, or a region it enters)."""
        return state in self._forbidden or self._in_forbidden_region(self.lattice.configuration(state))

    def check_transition(self, from_state: int, to_state: int) -> str | None:
        """None if the move is allowed, else "virtual" or "collision". Leaves ``state`` alone.

        "virtual": the target is a forbidden state, or a backbone point of the
        target or of a configuration on the way lies in a forbidden region.
        "collision": a simulated link touches a physical obstacle at one of the
        configurations on the way (the target included).
        """
        if to_state in self._forbidden:
            return "virtual"
        if not self.scenario.virtual_obstacles.regions and not self._obstacles:
            return None
        sweep = self._sweep(self.lattice.configuration(from_state), self.lattice.configuration(to_state))
        if any(self._in_forbidden_region(config) for config in sweep):
            return "virtual"
        if self._touches_obstacle(sweep):
            return "collision"
        return None

    def _sweep(self, start: kinematics.Configuration, end: kinematics.Configuration) -> list:
        """Configurations from just after ``start`` to ``end``, close enough that no obstacle is skipped over.

        The count comes from the longest path any backbone point travels, so a
        big bend of the proximal section is checked more finely than a small
        one of the distal section.
        """
        lengths = self.lattice.section_lengths
        fine = [kinematics.backbone(kinematics.interpolate(start, end, f), lengths) for f in np.linspace(0, 1, 17)]
        travel = np.linalg.norm(np.diff(np.array(fine), axis=0), axis=2).sum(axis=0).max()
        steps = max(1, math.ceil(travel / self.sweep_step_m))
        return [kinematics.interpolate(start, end, i / steps) for i in range(1, steps + 1)]

    def _in_forbidden_region(self, config: kinematics.Configuration) -> bool:
        regions = self.scenario.virtual_obstacles.regions
        if not regions:
            return False
        points = kinematics.backbone(config, self.lattice.section_lengths)
        return any(np.all((points > r.min_m) & (points < r.max_m), axis=1).any() for r in regions)

    def _touches_obstacle(self, sweep: list) -> bool:
        """Pose the simulated robot at each configuration, step once and ask PhysX for link-obstacle contacts."""
        if not self._obstacles:
            return False
        obstacles = {entity.find_component_by_type(sapien.physx.PhysxRigidStaticComponent) for entity in self._obstacles}
        try:
            for config in sweep:
                self._pose_robot(config)
                self._scene.step()
                for contact in self._scene.get_contacts():
                    a, b = contact.bodies
                    robot_meets_obstacle = (a in self._body_links and b in obstacles) or (b in self._body_links and a in obstacles)
                    if robot_meets_obstacle and any(p.separation <= 0.0 for p in contact.points):
                        return True
            return False
        finally:
            self._pose_robot(self.lattice.configuration(self.state))

    # --- scene changes (each drops the cached pictures) -----------------------

    def move_goal(self, position: tuple[float, float, float]) -> None:
        goal = self.scenario.goal.model_copy(update={"position_m": tuple(float(v) for v in position)})
        self.scenario = self.scenario.model_copy(update={"goal": goal})
        self._goal.pose = sapien.Pose(list(goal.position_m))
        self._images.clear()

    def add_obstacle(self, obstacle: Obstacle) -> int:
        """Add a physical obstacle; returns its index in ``scenario.obstacles``."""
        self._obstacles.append(self._add_obstacle_actor(obstacle))
        self.scenario = self.scenario.model_copy(update={"obstacles": [*self.scenario.obstacles, obstacle]})
        self._images.clear()
        return len(self._obstacles) - 1

    def remove_obstacle(self, index: int) -> None:
        """Remove the obstacle at ``index`` of ``scenario.obstacles``."""
        self._scene.remove_entity(self._obstacles.pop(index))
        remaining = [o for i, o in enumerate(self.scenario.obstacles) if i != index]
        self.scenario = self.scenario.model_copy(update={"obstacles": remaining})
        self._images.clear()

    @property
    def engine_scene(self) -> sapien.Scene:
        """The underlying ``sapien.Scene``, for tools that add their own views (they bypass the image cache)."""
        return self._scene

    def close(self) -> None:
        """Release the SAPIEN scene; the object is unusable afterwards."""
        self._images.clear()
        self._scene.clear()
        del self._scene, self._camera, self._robot, self._goal, self._obstacles

    def __enter__(self) -> TendrilScene:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # --- internals ------------------------------------------------------------

    @property
    def _k(self) -> int:
        return self.scenario.robot.links_per_section

    def _add_obstacle_actor(self, obstacle: Obstacle) -> sapien.Entity:
        return world.add_obstacle(self._scene, obstacle, f"obstacle.{obstacle.shape}")

    def _pose_robot(self, config: kinematics.Configuration) -> None:
        articulation = self._robot.articulation
        articulation.set_qpos(kinematics.chain_joint_angles(config, self._k))
        articulation.set_qvel(np.zeros(articulation.dof))
