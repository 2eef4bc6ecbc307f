"""The comparison report files: table, Pareto front, pictures (no bpy; their atomic writes: test_atomic.py)."""

import json
import math

import numpy as np
import pytest

from bumplab.comparison import report


def _result(technique, prep, render, error, **params):
    return {"technique": technique, "params": params, "view": "front", "prep_s": prep, "render_s": render,
            "normal_err_mean_deg": error, "normal_err_p95_deg": error, "psnr_db": 30.0, "mad": 0.01,
            "silhouette_iou": 0.9, "depth_err": 0.001}


RESULTS = [
    _result("BUMP", 0.0, 1.0, 5.0),
    _result("POM", 0.1, 2.0, 2.0, steps=8),
    _result("POM", 0.1, 3.0, 2.5, steps=16),   # slower and worse than steps=8: not on the front
    _result("DISPLACEMENT", 1.0, 4.0, 0.5, subdivision=4),
    _result("NORMAL", 0.5, 1.0, None),        # no error measured: never on the front
]


def test_pareto_front_keeps_only_undominated_setups():
    assert report.pareto_front(RESULTS) == [0, 1, 3]


def test_report_files_are_written_and_json_has_no_infinity(tmp_path):
    rep = {"reference": {"subdivision": 6}, "machine": {"cores": 2}, "blender": "4.5.15",
           "results": RESULTS + [dict(_result("REFERENCE", 0, 1, 0.0), psnr_db=math.inf)]}
    tile = np.zeros((8, 8, 4), np.float32)
    heat = report.error_heatmap(np.zeros((8, 8, 3)) + (0, 0, 1), np.zeros((8, 8, 3)) + (0, 0, 1),
                                np.ones((8, 8)), np.ones((8, 8)))
    md = report.write_report(tmp_path, rep, {"front": tile}, [("BUMP", "front", tile, heat)])
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "accuracy_vs_time.png", "contact_sheet.png", "report.json", "report.md", "techniques.png"]
    loaded = json.loads((tmp_path / "report.json").read_text())  # strict JSON: no Infinity token
    assert loaded["results"][-1]["psnr_db"] is None
    text = open(md).read()
    assert "| POM | steps=8 | front |" in text and "Pareto front" in text and "inf" in text


def test_heatmap_marks_silhouette_differences_magenta_and_scales_error():
    up = np.zeros((1, 3, 3)); up[...] = (0, 0, 1)
    tilted = up.copy(); tilted[0, 1] = (math.sin(math.radians(20)), 0, math.cos(math.radians(20)))
    alpha = np.ones((1, 3)); alpha[0, 2] = 0.0
    heat = report.error_heatmap(tilted, up, alpha, np.ones((1, 3)))
    assert heat[0, 0].tolist() == [0, 0, 0]
    assert heat[0, 1] == pytest.approx([1, 1, 1])
    assert heat[0, 2].tolist() == [1, 0, 1]
