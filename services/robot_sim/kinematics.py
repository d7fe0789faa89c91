"""Constant-curvature forward kinematics and its rigid-link discretisation.

Pure numpy, so the simulator's geometry can be tested without a renderer.

Conventions (Webster & Jones 2010): the base frame sits at the origin with the
backbone along +z. A section of arc length ``l`` bent by angle ``theta`` in
bending plane ``phi`` has the transform ``Rz(phi) . A(theta, l) . Rz(-phi)``,
where ``A`` is the planar arc that bends +z towards +x (a rotation ``Ry(theta)``
and a translation ``(l (1 - cos theta) / theta, 0, l sin theta / theta)``).
The trailing ``Rz(-phi)`` makes phi irrelevant when theta = 0: a straight
section leaves its end frame exactly as it found it, whatever its phi.

Discretisation into ``k`` rigid links of length ``l / k`` per section: in the
section's twisted frame (after ``Rz(phi)``) the joints bend about y by
``theta / (2k)`` at the section's first joint, ``theta / k`` at the ``k - 1``
joints between links and ``theta / (2k)`` after the last link. The link end
points then form a regular polygon whose side subtends ``theta / k``, i.e.
they lie on an arc of the right angle ``theta`` (so the end orientation is
exact) and of a radius larger by ``x / sin x`` with ``x = theta / (2k)``
(0.3 % for 180 deg and k = 12), which bounds the tip position error.

The joint sequence, base to tip, is the one the simulator's articulation uses:
for section ``i`` a twist about z by ``phi_i - phi_(i-1)`` (``phi_(-1) = 0``),
then its ``k + 1`` bends about y; after the last section a twist by
``-phi_last``. This is ``Rz(phi_i) . bends . Rz(-phi_i)`` per section with the
inner twists merged.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

Configuration = Sequence[tuple[float, float]]  # per section: (bending angle, bending plane), radians


def rot_z(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0, 0.0], [s, c, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]])


def rot_y(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, 0.0, s, 0.0], [0.0, 1.0, 0.0, 0.0], [-s, 0.0, c, 0.0], [0.0, 0.0, 0.0, 1.0]])


def translate_z(distance: float) -> np.ndarray:
    t = np.eye(4)
    t[2, 3] = distance
    return t


def planar_arc(theta: float, length: float) -> np.ndarray:
    """The arc bending +z towards +x by ``theta`` over ``length``, stable at theta = 0."""
    t = rot_y(theta)
    half_sinc = np.sinc(theta / (2 * np.pi))  # sin(theta/2) / (theta/2)
    t[0, 3] = length * theta / 2 * half_sinc**2  # l (1 - cos theta) / theta
    t[2, 3] = length * np.sinc(theta / np.pi)  # l sin theta / theta
    return t


def section_transform(theta: float, phi: float, length: float) -> np.ndarray:
    """Base-to-end transform of one constant-curvature section."""
    return rot_z(phi) @ planar_arc(theta, length) @ rot_z(-phi)


def tip_pose(config: Configuration, lengths: Sequence[float]) -> np.ndarray:
    """World pose (4x4) of the analytic backbone's tip."""
    _check(config, lengths)
    pose = np.eye(4)
    for (theta, phi), length in zip(config, lengths):
        pose = pose @ section_transform(theta, phi, length)
    return pose


def backbone(config: Configuration, lengths: Sequence[float], points_per_section: int = 24) -> np.ndarray:
    """(n, 3) points along the analytic backbone, base first, tip last."""
    _check(config, lengths)
    fractions = np.linspace(0.0, 1.0, points_per_section + 1)[1:]
    points = [np.zeros((1, 3))]
    base = np.eye(4)
    for (theta, phi), length in zip(config, lengths):
        # the arc in its bending plane, (l f (1 - cos)/theta, 0, l f sin/theta) at angle theta f, turned by phi
        angle = theta * fractions
        radial = length * fractions * angle / 2 * np.sinc(angle / (2 * np.pi)) ** 2
        axial = length * fractions * np.sinc(angle / np.pi)
        local = np.stack([radial * np.cos(phi), radial * np.sin(phi), axial], axis=1)
        points.append(local @ base[:3, :3].T + base[:3, 3])
        base = base @ section_transform(theta, phi, length)
    return np.concatenate(points)


def chain_joint_angles(config: Configuration, links_per_section: int) -> np.ndarray:
    """Joint angles of the rigid chain, in the order of ``chain_joint_kinds``."""
    k = links_per_section
    angles: list[float] = []
    previous_phi = 0.0
    for theta, phi in config:
        angles.append(phi - previous_phi)
        angles.extend([theta / (2 * k)] + [theta / k] * (k - 1) + [theta / (2 * k)])
        previous_phi = phi
    angles.append(-previous_phi)
    return np.array(angles)


def chain_joint_kinds(n_sections: int, links_per_section: int) -> list[str]:
    """Per joint, base to tip: "twist" (about z) or "bend" (about y, followed by a link when not last)."""
    per_section = ["twist"] + ["bend"] * (links_per_section + 1)
    return per_section * n_sections + ["twist"]


def chain_frames(config: Configuration, lengths: Sequence[float], links_per_section: int) -> list[np.ndarray]:
    """World pose of the frame after every joint of the rigid chain; the last is the tip."""
    _check(config, lengths)
    k = links_per_section
    angles = chain_joint_angles(config, k)
    kinds = chain_joint_kinds(len(config), k)
    frames = []
    pose = np.eye(4)
    joint = 0
    for length in lengths:
        for position in range(k + 2):  # twist, then k + 1 bends
            pose = pose @ (rot_z(angles[joint]) if kinds[joint] == "twist" else rot_y(angles[joint]))
            frames.append(pose)
            if 1 <= position <= k:  # a rigid link follows bends 0 .. k-1
                pose = pose @ translate_z(length / k)
            joint += 1
    frames.append(pose @ rot_z(angles[joint]))
    return frames


def interpolate(start: Configuration, end: Configuration, fraction: float) -> list[tuple[float, float]]:
    """The configuration ``fraction`` of the way from start to end.

    Bending angles move linearly; a bending plane turns the short way round,
    so a wrapping phi step (240 -> 0 deg) sweeps 120 deg, not 240.
    """
    out = []
    for (t0, p0), (t1, p1) in zip(start, end):
        dphi = (p1 - p0 + np.pi) % (2 * np.pi) - np.pi
        out.append((t0 + (t1 - t0) * fraction, p0 + dphi * fraction))
    return out


def _check(config: Configuration, lengths: Sequence[float]) -> None:
    if len(config) != len(lengths):
        raise ValueError(f"{len(config)} section configurations for {len(lengths)} section lengths")
