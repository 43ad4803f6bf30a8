"""A recording's samples as CSV or MATLAB bytes (the recordings API and the notebook's zip share them)."""

from __future__ import annotations

import io
import json
from typing import Any

import numpy as np
from scipy.io import savemat


def file_name(rec: dict[str, Any]) -> str:
    return f"gantry-{rec['session_id']}-{rec['id']}-{rec['label']}".replace(" ", "_").replace("/", "_")


def to_csv(rec: dict[str, Any], data: np.ndarray) -> str:
    buf = io.StringIO()
    plan = f", plan {json.dumps(rec['plan'])}" if rec.get("plan") else ""
    buf.write(f"# gantry-lab recording {rec['id']} '{rec['label']}', {rec['backend']}, "
              f"{rec['sample_rate_hz']:g} Hz, controller {json.dumps(rec['controller'])}{plan}, "
              f"gaps (s) {json.dumps(rec['gaps'])}, t_start_s {rec['t_start_s']!r}\n")
    buf.write("t_s,x_m,alpha_rad,v\n")
    np.savetxt(buf, data, delimiter=",", fmt="%.9g")
    return buf.getvalue()


def to_mat(rec: dict[str, Any], data: np.ndarray) -> bytes:
    out = io.BytesIO()
    savemat(out, {"t": data[:, 0], "x_c": data[:, 1], "alpha": data[:, 2], "v": data[:, 3],
                  "sample_rate_hz": rec["sample_rate_hz"], "label": rec["label"],
                  "controller": json.dumps(rec["controller"]), "plan": json.dumps(rec.get("plan")),
                  "t_start_s": rec["t_start_s"],
                  "K": np.asarray(rec["controller"].get("K", []), dtype=float)}, oned_as="column")
    return out.getvalue()
