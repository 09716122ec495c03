"""Reading a sweep folder with pyarrow: run a small study (the shipped smoke study, its
first 8 runs), then read every finished run as one table. Needs ``torquemin[sweep]``.

Run: ``python examples/read_sweep.py [FOLDER]`` (default: a temporary folder).
"""

import sys
import tempfile
from pathlib import Path

import pyarrow.dataset as ds

from torquemin.sweeps.study import load_study
from torquemin.sweeps.sweep import run_sweep

folder = Path(sys.argv[1]) if len(sys.argv) > 1 else Path(tempfile.mkdtemp()) / "smoke"
study = load_study(Path(__file__).resolve().parents[1] / "studies" / "smoke.toml")
run_sweep(study, folder, workers=0, max_runs=8, progress=False)

table = ds.dataset(folder / "runs", format="parquet").to_table(
    columns=["method", "params", "motion_id", "peak_normalised_torque",
             "final_joint_speed_norm", "max_tracking_error"])
print(f"{table.num_rows} runs in {folder}")
for row in table.sort_by("method").to_pylist():
    print(f"{row['method']:5s} {row['params']:22s} peak |tau|/limit "
          f"{row['peak_normalised_torque']:.2f}  final ||qd|| "
          f"{row['final_joint_speed_norm']:.3f} rad/s")
