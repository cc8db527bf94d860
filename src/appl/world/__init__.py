"""Worlds: BARN, generated BARN-like worlds, hand-built courses, ROS maps and appl world files."""

from appl.world.barn import load_barn_world
from appl.world.courses import load_course, make_course
from appl.world.fileformat import load_world_file, save_world
from appl.world.generator import generate_world
from appl.world.mapfile import load_ros_map
from appl.world.registry import resolve_worlds
from appl.world.validate import check_world
from appl.world.world import Pose2D, World, WorldError

__all__ = [
    "Pose2D",
    "World",
    "WorldError",
    "check_world",
    "generate_world",
    "load_barn_world",
    "load_course",
    "load_ros_map",
    "load_world_file",
    "make_course",
    "resolve_worlds",
    "save_world",
]
