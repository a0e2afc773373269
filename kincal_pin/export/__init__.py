"""Corrections written out in the forms descriptions consume (the room of the exports):

- urdf.py: the corrected URDF (a lossless copy of the loaded URDF, every origin corrected);
- origins_yaml.py: the corrected joint origins as YAML (x y z roll pitch yaw, and the delta),
  for xacros that read their origins from a file (UR's ``default_kinematics.yaml``);
- xacro_source.py: the description's own xacro with the corrections written back into the
  ``<origin>`` or ``<xacro:property>`` they came from, and a note of those that cannot be;
- corrections.py: what all three write, computed once from the calibrated model.
"""

from .origins_yaml import export_origins_yaml, origins_dict
from .urdf import ExportedURDF, export_urdf
from .xacro_source import ExportedXacro, export_xacro

__all__ = ["ExportedURDF", "ExportedXacro", "export_origins_yaml", "export_urdf", "export_xacro",
           "origins_dict"]
