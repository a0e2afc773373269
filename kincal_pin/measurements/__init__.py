"""Measurement types and their data: one file per type, each gives residual + Jacobian.

``dataset`` holds the typed measurement container and its checks, ``csv_io`` the CSV
contract, ``position`` and ``pose`` the residuals.
"""

from .csv_io import read_csv, write_csv
from .dataset import KincalWarning, MarkerData, Measurements, from_arrays
from .pose import orientation_residual
from .position import position_residual

__all__ = ["read_csv", "write_csv", "KincalWarning", "MarkerData", "Measurements", "from_arrays",
           "orientation_residual", "position_residual"]
