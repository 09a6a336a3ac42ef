"""The firmware model of the pqlf navigation controller (what runs on the robot)."""

from controller.errors import ExportError, FrameError, LinkError, ModelError, PqlfError
from controller.steering import (
    CLEAR_CLASS,
    DEFAULT_THRESHOLD_CM,
    NUM_CLASSES,
    STEERING_TABLE,
    SteeringCase,
    classify,
    classify_many,
)

__all__ = [
    "CLEAR_CLASS",
    "DEFAULT_THRESHOLD_CM",
    "NUM_CLASSES",
    "STEERING_TABLE",
    "ExportError",
    "FrameError",
    "LinkError",
    "ModelError",
    "PqlfError",
    "SteeringCase",
    "classify",
    "classify_many",
]
