"""Blocking contact: the robot cannot enter an obstacle; it stalls against it or slides along it.

BARN's timing runner and the APPLR code's environment do not end a trial on contact (they have no collision
check); in Gazebo the Jackal then pushes against the cylinder: the physics engine stops the motion into it and
keeps the part along its surface. `block_motion` does the same on one physics step of the kinematic base: it keeps
the largest part of the step that leaves the real footprint clear of every obstacle, trying the whole step, then
the step with the translation projected on the contact's tangent (sliding, found to 10 degrees), then the rotation
alone, then nothing.
"""

from __future__ import annotations

import math

from appl.robot.geometry import Geometry

_SLIDE_ANGLES = tuple(math.radians(a) for a in range(10, 90, 10))


def _free(geometry: Geometry, x: float, y: float, yaw: float, half_l: float, half_w: float) -> bool:
    return geometry.clearance(x, y, yaw, half_l, half_w, 0.05) >= 0.0


def block_motion(geometry: Geometry, prev: tuple[float, float, float], new: tuple[float, float, float],
                 half_l: float, half_w: float) -> tuple[tuple[float, float, float], bool]:
    """The pose the base reaches on a step from `prev` toward `new` when obstacles block it.

    :param geometry: the world's geometry
    :param prev: (x, y, yaw) before the step (clear of obstacles)
    :param new: (x, y, yaw) the free base would reach
    :param half_l: half the real footprint length (m)
    :param half_w: half the real footprint width (m)
    :return: ((x, y, yaw) reached, True if the step was blocked in part or whole)
    """
    if _free(geometry, *new, half_l, half_w):
        return new, False
    px, py, pyaw = prev
    nx, ny, nyaw = new
    dx, dy = nx - px, ny - py
    if dx * dx + dy * dy > 1e-14:
        # slide: the motion projected on the contact's tangent is the step turned by the angle a between the
        # step and the tangent, scaled by cos(a); the smallest a that leaves the footprint clear finds the tangent
        for a in _SLIDE_ANGLES:
            c, sn = math.cos(a), math.sin(a)
            for sign in (1.0, -1.0):
                sx = c * (c * dx - sign * sn * dy)
                sy = c * (sign * sn * dx + c * dy)
                for yaw in (nyaw, pyaw):
                    cand = (px + sx, py + sy, yaw)
                    if _free(geometry, *cand, half_l, half_w):
                        return cand, True
    if _free(geometry, px, py, nyaw, half_l, half_w):
        return (px, py, nyaw), True
    return (px, py, pyaw), True
