"""Measurement types and their data: one file per type, each gives residual + Jacobian.

``dataset`` holds the typed measurement container and its checks, ``csv_io`` the CSV
contract, ``bag`` ROS recordings (``from_bag``: one pose per still stretch, ``still``),
``position`` and ``pose`` the residuals.
"""

from .bag import from_bag, read_bag
from .csv_io import read_csv, write_csv
from .dataset import KincalWarning, MarkerData, Measurements, from_arrays
from .pose import orientation_residual
from .position import position_residual

__all__ = ["from_bag", "read_bag", "read_csv", "write_csv", "KincalWarning", "MarkerData",
           "Measurements", "from_arrays",
           "orientation_residual", "position_residual"]
