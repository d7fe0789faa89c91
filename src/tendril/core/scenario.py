"""The scenario schema: robot, camera, goal, obstacles and learning rates.

A scenario file is JSON validated by these models; unknown fields are errors,
so a typo never passes silently. Units are in the field names (``_m``,
``_deg``). Coordinates: the robot's base is at the origin and points along
+z; positive bending at bending plane 0 bends towards +x. The paper's figures
look at the robot from +y, so +x is on the viewer's left (docs/lattice.md).
"""

from __future__ import annotations

import math
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from .lattice import MAX_DOF_VALUES, Dof, Lattice, check_lattice_size

Vec3 = tuple[float, float, float]
Vec4 = tuple[float, float, float, float]
PAPER_FEATURES = ("dI_avg", "dS_obj", "B")  # Eq. 8
CENTRING_FEATURE = "dC"  # the goal's change of distance from the image centre (Sec. IV.A's future work)
Unit = Annotated[float, Field(ge=0.0, le=1.0)]


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class Section(Strict):
    name: str = Field(min_length=1)
    length_m: float = Field(gt=0.0, le=10.0)
    bending_deg: list[float] = Field(min_length=1, max_length=MAX_DOF_VALUES,
                                     description="lattice values of the bending angle")
    phi_deg: list[float] | None = Field(None, min_length=1, max_length=MAX_DOF_VALUES,
                                        description="bending planes; omit for planar")
    phi_wrap: bool = Field(False, description="phi steps wrap around (last value +1 gives the first)")

    @field_validator("bending_deg", "phi_deg")
    @classmethod
    def _distinct(cls, values: list[float] | None) -> list[float] | None:
        if values is not None and len(set(values)) != len(values):
            raise ValueError("values must be distinct")
        if values is not None and any(abs(v) > 360 for v in values):
            raise ValueError("angles must lie within [-360, 360] degrees")
        return values


class Robot(Strict):
    sections: list[Section] = Field(min_length=1, max_length=4)
    links_per_section: int = Field(12, ge=2, le=200)
    radius_m: float = Field(0.005, gt=0.0, le=0.2)
    action_labels: list[str] | None = None

    @model_validator(mode="after")
    def _bounded_lattice(self) -> Robot:
        # From the value-list lengths alone, before any lattice exists: every
        # reader of a scenario (CLI, learner, gateway) refuses a huge one at once.
        check_lattice_size(self.dof_sizes())
        return self

    def dof_sizes(self) -> list[int]:
        """The number of values of each DoF, in lattice order (section by section, kappa before phi)."""
        sizes: list[int] = []
        for sec in self.sections:
            sizes.append(len(sec.bending_deg))
            if sec.phi_deg is not None:
                sizes.append(len(sec.phi_deg))
        return sizes


class Camera(Strict):
    width: int = Field(64, ge=8, le=1024)
    height: int = Field(64, ge=8, le=1024)
    fov_deg: float = Field(60.0, gt=1.0, lt=179.0, description="vertical field of view")
    near_m: float = Field(0.01, gt=0.0)
    far_m: float = Field(50.0, gt=0.0, le=1000.0, description="beyond this nothing renders: keep the room inside")


class Goal(Strict):
    position_m: Vec3
    radius_m: float = Field(0.08, gt=0.0, le=2.0)
    color_rgb: tuple[Unit, Unit, Unit] = (0.1, 0.4, 1.0)


class Segmentation(Strict):
    """Colour segmentation of the goal in OpenCV's HSV (H 0..179, S and V 0..255)."""

    hsv_low: tuple[int, int, int] = (85, 90, 60)
    hsv_high: tuple[int, int, int] = (135, 255, 255)
    min_pixels: int = Field(1, ge=1, description="fewer goal pixels than this count as no goal")
    saturation_fraction: float = Field(0.1, gt=0.0, le=1.0, description="S_obj = 1 at this share of the frame")

    @model_validator(mode="after")
    def _ordered(self) -> Segmentation:
        for lo, hi, limit in zip(self.hsv_low, self.hsv_high, (179, 255, 255)):
            if not 0 <= lo <= hi <= limit:
                raise ValueError("need 0 <= hsv_low <= hsv_high <= (179, 255, 255)")
        return self


class Box(Strict):
    shape: Literal["box"]
    position_m: Vec3
    half_size_m: tuple[float, float, float]
    color_rgb: tuple[Unit, Unit, Unit] = (0.3, 0.3, 0.3)


class Sphere(Strict):
    shape: Literal["sphere"]
    position_m: Vec3
    radius_m: float = Field(gt=0.0)
    color_rgb: tuple[Unit, Unit, Unit] = (0.3, 0.3, 0.3)


class Capsule(Strict):
    """A capsule along its local x axis, turned by ``quaternion_wxyz``."""

    shape: Literal["capsule"]
    position_m: Vec3
    radius_m: float = Field(gt=0.0)
    half_length_m: float = Field(gt=0.0)
    quaternion_wxyz: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    color_rgb: tuple[Unit, Unit, Unit] = (0.3, 0.3, 0.3)


Obstacle = Annotated[Box | Sphere | Capsule, Field(discriminator="shape")]


class Region(Strict):
    """An axis-aligned box of workspace the robot must not enter."""

    min_m: Vec3
    max_m: Vec3

    @model_validator(mode="after")
    def _ordered(self) -> Region:
        if any(lo >= hi for lo, hi in zip(self.min_m, self.max_m)):
            raise ValueError("min_m must be below max_m on every axis")
        return self


class VirtualObstacles(Strict):
    states: list[str] = Field(default_factory=list, description="forbidden states by name, e.g. 'S7'")
    regions: list[Region] = Field(default_factory=list)


class Room(Strict):
    """The robot's surroundings: a dark floor, dark lower walls, a bright ceiling and upper walls.

    It gives the brightness cues the paper's Table I implies (docs/world.md):
    a view that looks down sees the dark floor, one that looks up the bright
    ceiling, a horizontal one half of each. Everything in it is visual only.
    """

    half_width_m: float = Field(20.0, gt=0.0, le=100.0, description="walls at +-this in x and y, about the base")
    floor_z_m: float = Field(-0.3, ge=-50.0, le=50.0, description="below the lowest tip")
    horizon_z_m: float = Field(2.5, ge=-50.0, le=50.0, description="walls are dark below this height, bright above")
    ceiling_z_m: float = Field(15.0, ge=-50.0, le=100.0)
    floor_rgb: tuple[Unit, Unit, Unit] = (0.0, 0.0, 0.0)
    sky_rgb: tuple[Unit, Unit, Unit] = Field((0.65, 0.65, 0.65), description="emitted by the ceiling and upper walls")

    @model_validator(mode="after")
    def _ordered(self) -> Room:
        if not self.floor_z_m < self.horizon_z_m < self.ceiling_z_m:
            raise ValueError("need floor_z_m < horizon_z_m < ceiling_z_m")
        return self


class World(Strict):
    ambient_rgb: tuple[Unit, Unit, Unit] = (0.03, 0.03, 0.03)
    goal_light: float = Field(2.5, ge=0.0, le=100.0, description="emission strength of the goal: brighter than the sky")
    room: Room | None = Field(Room(), description="surroundings with brightness cues; null: an empty dark world")


class Learning(Strict):
    """Hyper-parameters of Algorithm 1, in one place."""

    alpha: float = Field(0.1, gt=0.0, le=10.0, description="actor learning rate (line 8)")
    beta: float = Field(0.3, gt=0.0, le=10.0, description="critic learning rate (line 9)")
    gamma: float = Field(0.95, ge=0.0, le=1.0, description="discount factor (line 7)")
    iterations: int = Field(1500, ge=1, le=10_000_000)
    theta0: Vec3 | Vec4 = Field((0.0, 0.0, 0.0), description="one coefficient per feature (default zeros)")
    w0: Vec3 | Vec4 = Field((0.0, 0.0, 0.0), description="one weight per feature (default zeros)")
    # Left out of a dump when it is the paper's, so a 3-feature scenario serialises as it always did.
    features: tuple[str, ...] = Field(PAPER_FEATURES, exclude_if=lambda f: f == PAPER_FEATURES,
                                      description='Phi(s, a): the paper\'s ["dI_avg", "dS_obj", "B"], '
                                                  'optionally followed by "dC" (centring, Sec. IV.A)')

    @model_validator(mode="before")
    @classmethod
    def _zeros_per_feature(cls, data: object) -> object:
        # theta0 and w0 default to zeros of the features' length, not always three
        if isinstance(data, dict) and isinstance(data.get("features"), (list, tuple)):
            zeros = (0.0,) * len(data["features"])
            data = {"theta0": zeros, "w0": zeros, **data}
        return data

    @field_validator("features")
    @classmethod
    def _known_features(cls, features: tuple[str, ...]) -> tuple[str, ...]:
        if features not in (PAPER_FEATURES, PAPER_FEATURES + (CENTRING_FEATURE,)):
            raise ValueError(f"learning.features must be {list(PAPER_FEATURES)} (the paper's, in that order), "
                             f"optionally followed by {CENTRING_FEATURE!r}; got {list(features)}")
        return features

    @model_validator(mode="after")
    def _one_coefficient_per_feature(self) -> Learning:
        for name in ("theta0", "w0"):
            if len(getattr(self, name)) != len(self.features):
                raise ValueError(f"learning.{name} has {len(getattr(self, name))} components; learning.features "
                                 f"names {len(self.features)}")
        return self

    @property
    def centring(self) -> bool:
        """Whether Phi(s, a) carries the centring feature dC (Sec. IV.A)."""
        return CENTRING_FEATURE in self.features


class Motion(Strict):
    """Uncertain transitions (Sec. IV, core/motion.py): all off by default, as the paper assumes."""

    fail_probability: float = Field(0.0, ge=0.0, le=1.0, description="an allowed move misses: the robot stays put")
    slip_probability: float = Field(0.0, ge=0.0, le=1.0,
                                    description="an allowed move lands on a lattice neighbour of its target")
    duration_s: float = Field(0.0, ge=0.0, le=60.0, description="the simulated robot takes this long for a move")
    seed: int = Field(0, ge=0, le=2**63 - 1, description="with the learner's step keys, fixes every outcome")

    @model_validator(mode="after")
    def _one_outcome(self) -> Motion:
        if self.fail_probability + self.slip_probability > 1.0:
            raise ValueError("motion.fail_probability + motion.slip_probability must not exceed 1")
        return self

    @property
    def uncertain(self) -> bool:
        """Whether a move may end elsewhere than its target."""
        return self.fail_probability > 0.0 or self.slip_probability > 0.0


class Scenario(Strict):
    name: str = Field(min_length=1, pattern=r"^[A-Za-z0-9_.-]+$")
    description: str = ""
    robot: Robot
    camera: Camera = Camera()
    goal: Goal
    segmentation: Segmentation = Segmentation()
    world: World = World()
    obstacles: list[Obstacle] = Field(default_factory=list)
    virtual_obstacles: VirtualObstacles = VirtualObstacles()
    learning: Learning = Learning()
    # Left out of a dump when off, so a scenario without it serialises as it always did.
    motion: Motion = Field(Motion(), exclude_if=lambda m: m == Motion(),
                           description="uncertain transitions and move durations (off: the paper's guarantee)")

    @model_validator(mode="after")
    def _consistent(self) -> Scenario:
        lattice = self.lattice()
        room = self.world.room
        if room is not None:
            reach = self.robot_length_m + math.hypot(room.half_width_m * math.sqrt(2),
                                                    max(room.ceiling_z_m, -room.floor_z_m))
            if reach > self.camera.far_m:
                raise ValueError(f"the room reaches {reach:.1f} m from the tip, beyond camera.far_m {self.camera.far_m:g}:"
                                 " its far parts would render black; raise far_m or shrink the room")
        unknown = [s for s in self.virtual_obstacles.states if not _is_state(lattice, s)]
        if unknown:
            raise ValueError(f"virtual_obstacles.states names unknown states {unknown} (valid: S1..S{lattice.n_states})")
        return self

    def lattice(self) -> Lattice:
        dofs: list[Dof] = []
        for i, sec in enumerate(self.robot.sections):
            dofs.append(Dof(i, "kappa", tuple(sec.bending_deg)))
            if sec.phi_deg is not None:
                dofs.append(Dof(i, "phi", tuple(sec.phi_deg), wrap=sec.phi_wrap))
        labels = tuple(self.robot.action_labels) if self.robot.action_labels else None
        if labels is not None and len(labels) != 3 * len(dofs):
            raise ValueError(f"robot.action_labels has {len(labels)} labels, the lattice has {3 * len(dofs)} actions")
        return Lattice(tuple(dofs), tuple(s.length_m for s in self.robot.sections), labels)

    @property
    def robot_length_m(self) -> float:
        return math.fsum(s.length_m for s in self.robot.sections)

    def virtual_state_indices(self) -> list[int]:
        lattice = self.lattice()
        return sorted(lattice.state_index(s) for s in self.virtual_obstacles.states)


def _is_state(lattice: Lattice, name: str) -> bool:
    """Whether ``name`` names a state of ``lattice``, without listing the lattice's names."""
    try:
        lattice.state_index(name)
    except ValueError:
        return False
    return True
