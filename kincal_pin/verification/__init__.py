"""Accuracy as commanded against attained (ISO 9283): the confirmatory experiment's figures.

``attained.py`` reads and writes the tables of tool poses (targets, attained), ``iso9283.py``
computes the standard's AP and RP and seed 004's Table III / IV indices, ``verify.py`` pairs
targets with the attained poses of the nominal and compensated commands, ``report.py``
writes the text, Markdown, HTML and JSON reports with their plots.
"""

from .attained import PoseTable, read_commands, read_pose_table, write_pose_table
from .experiment import Experiment, confirmatory_experiment
from .iso9283 import Accuracy, PoseFigures, accuracy, improvement, pose_figures
from .verify import Verification, verify

__all__ = ["Accuracy", "Experiment", "PoseFigures", "PoseTable", "Verification", "accuracy",
           "confirmatory_experiment", "improvement", "pose_figures", "read_commands",
           "read_pose_table", "verify", "write_pose_table"]
