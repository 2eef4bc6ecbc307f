"""The comparison report: report.json, report.md, contact_sheet.png and accuracy_vs_time.png (no bpy).

matplotlib draws the two pictures; it is imported only here, so the add-on itself never needs it.
Every file is written atomically (`atomic.atomic_write`).
"""

import json
import math
import os

import numpy as np

from ..atomic import atomic_write, write_text
from ..bake.metrics import angle_between_deg, coverage

ERROR_KEY = "normal_err_mean_deg"


def total_seconds(result):
    return result["prep_s"] + result["render_s"]


def pareto_front(results, error_key=ERROR_KEY):
    """Indices of the results no other result beats in both time and error (None errors are left out)."""
    candidates = [i for i, r in enumerate(results) if r.get(error_key) is not None]
    front = []
    for i in candidates:
        t_i, e_i = total_seconds(results[i]), results[i][error_key]
        dominated = any(
            total_seconds(results[j]) <= t_i and results[j][error_key] <= e_i
            and (total_seconds(results[j]) < t_i or results[j][error_key] < e_i)
            for j in candidates if j != i)
        if not dominated:
            front.append(i)
    return sorted(front, key=lambda i: total_seconds(results[i]))


def _json_safe(value):
    # JSON has no infinity: an identical image's PSNR is written as null (the Markdown says "inf").
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    if isinstance(value, np.generic):
        return _json_safe(value.item())
    return value


def _params_text(params):
    return ", ".join(f"{k}={v}" for k, v in params.items()) if params else "-"


def _cell(value, digits=3):
    if value is None:
        return "-"
    if isinstance(value, float):
        return "inf" if math.isinf(value) else f"{value:.{digits}f}"
    return str(value)


def _reference_text(ref):
    text = f"Reference: {ref.get('technique', '?')} at subdivision level {ref.get('subdivision', '?')}"
    change, noise = ref.get("change_from_previous_level"), ref.get("render_noise")
    if change and noise:
        verdict = "less" if ref.get("converged") else "MORE (not converged)"
        text += (f"; one more level changed the renders by {change['normal_err_mean_deg']:.2f}° and MAD "
                 f"{change['mad']:.4f}, {verdict} than the render noise between two seeds "
                 f"({noise['normal_err_mean_deg']:.2f}°, MAD {noise['mad']:.4f})")
    others = {k: v for k, v in ref.items()
              if k not in {"technique", "subdivision", "change_from_previous_level", "render_noise", "converged"}}
    return text + (f". {_params_text(others)}." if others else ".")


def markdown(report):
    lines = [
        "# BumpLab comparison",
        "",
        f"Blender {report['blender']}; machine: {_params_text(report['machine'])}.",
        "",
        _reference_text(report["reference"]),
        "",
        "| technique | params | view | prep s | render s | normal err mean ° | p95 ° | PSNR dB | MAD | silhouette IoU | depth err m |",
        "| --- | --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for r in report["results"]:
        lines.append("| " + " | ".join([
            r["technique"], _params_text(r["params"]), r.get("view", "-"), _cell(r["prep_s"]), _cell(r["render_s"]),
            _cell(r["normal_err_mean_deg"], 2), _cell(r["normal_err_p95_deg"], 2), _cell(r["psnr_db"], 1),
            _cell(r["mad"], 4), _cell(r["silhouette_iou"], 4), _cell(r["depth_err"], 5)]) + " |")
    for view in dict.fromkeys(r.get("view", "-") for r in report["results"]):
        rows = [r for r in report["results"] if r.get("view", "-") == view]
        front = pareto_front(rows)
        if front:
            lines += ["", f"Pareto front, view {view} (no other setup is both faster and more accurate): " + "; ".join(
                f"{rows[i]['technique']} ({_params_text(rows[i]['params'])})" for i in front) + "."]
    return "\n".join(lines) + "\n"


def error_heatmap(normals, reference_normals, alpha, reference_alpha, vmax_deg=20.0):
    """RGB (H, W, 3) in 0..1: black = no error, yellow-white = vmax_deg or more; magenta where only one covers."""
    both = coverage(alpha) & coverage(reference_alpha)
    either = coverage(alpha) | coverage(reference_alpha)
    t = np.clip(angle_between_deg(normals, reference_normals) / vmax_deg, 0.0, 1.0)
    heat = np.stack([np.clip(3 * t, 0, 1), np.clip(3 * t - 1, 0, 1), np.clip(3 * t - 2, 0, 1)], axis=-1)
    heat[~both] = 0.0
    heat[either & ~both] = (1.0, 0.0, 1.0)
    return heat


def _display(combined):
    # Linear to sRGB-ish for viewing, over a grey background where the film is transparent.
    rgb = np.clip(combined[..., :3], 0.0, 1.0) ** (1 / 2.2)
    alpha = np.clip(combined[..., 3:4], 0.0, 1.0)
    return rgb * alpha + 0.25 * (1.0 - alpha)


def slug(params):
    return "_".join(f"{k}{v}" for k, v in params.items()).lower() or "default"


def write_thumbnail(path, combined):
    """One render as an 8-bit PNG, for the README and quick looks."""
    from ..bake.images import write_image

    os.makedirs(os.path.dirname(path), exist_ok=True)
    write_image(path, _display(combined), depth="8")


def write_contact_sheet(path, reference_tiles, tiles):
    """reference_tiles: {view: combined}; tiles: [(label, view, combined, heatmap)], one row each."""
    import matplotlib
    matplotlib.use("Agg")
    from matplotlib import pyplot as plt

    rows = 1 + len(tiles)
    figure, axes = plt.subplots(rows, 3, figsize=(9, 2.4 * rows), squeeze=False)
    for ax in axes.flat:
        ax.axis("off")
    for column, (view, combined) in enumerate(list(reference_tiles.items())[:3]):
        axes[0][column].imshow(_display(combined))
        axes[0][column].set_title(f"reference, {view}", fontsize=8)
    for row, (label, view, combined, heatmap) in enumerate(tiles, start=1):
        axes[row][0].imshow(_display(reference_tiles[view]))
        axes[row][0].set_title(f"reference, {view}", fontsize=8)
        axes[row][1].imshow(_display(combined))
        axes[row][1].set_title(label, fontsize=8)
        axes[row][2].imshow(heatmap)
        axes[row][2].set_title("normal error (0 to 20°; magenta: silhouette)", fontsize=8)
    figure.tight_layout()
    atomic_write(path, lambda tmp: figure.savefig(tmp, dpi=80, format="png"))
    plt.close(figure)


def write_technique_strip(path, reference_tiles, tiles):
    """One thumbnail per technique (its costliest setup) beside the reference, a row per view."""
    import matplotlib
    matplotlib.use("Agg")
    from matplotlib import pyplot as plt

    views = list(reference_tiles)
    chosen = {}
    for label, view, combined, _heat in tiles:
        chosen[(label.split(" ", 1)[0], view)] = (label, combined)  # later setups cost more: the last wins
    techniques = list(dict.fromkeys(key[0] for key in chosen))
    figure, axes = plt.subplots(len(views), 1 + len(techniques), figsize=(2.2 * (1 + len(techniques)),
                                                                          1.9 * len(views)), squeeze=False)
    for row, view in enumerate(views):
        cells = [(f"reference ({view})", reference_tiles[view])]
        cells += [chosen.get((t, view), (t, None)) for t in techniques]
        for ax, (label, combined) in zip(axes[row], cells):
            ax.axis("off")
            if combined is not None:
                ax.imshow(_display(combined))
            ax.set_title(label, fontsize=7)
    figure.tight_layout()
    atomic_write(path, lambda tmp: figure.savefig(tmp, dpi=90, format="png"))
    plt.close(figure)


def write_accuracy_plot(path, results, error_key=ERROR_KEY):
    """Error against time, one panel per camera view, one line per technique, that view's Pareto front marked."""
    import matplotlib
    matplotlib.use("Agg")
    from matplotlib import pyplot as plt

    views = list(dict.fromkeys(r.get("view", "-") for r in results)) or ["-"]
    figure, axes = plt.subplots(1, len(views), figsize=(6 * len(views), 4.5), squeeze=False)
    for ax, view in zip(axes[0], views):
        rows = [r for r in results if r.get("view", "-") == view]
        for technique in dict.fromkeys(r["technique"] for r in rows):
            points = sorted((total_seconds(r), r[error_key]) for r in rows
                            if r["technique"] == technique and r.get(error_key) is not None)
            if points:
                ax.plot(*zip(*points), marker="o", label=technique)
        front = [rows[i] for i in pareto_front(rows, error_key)]
        if front:
            ax.plot([total_seconds(r) for r in front], [r[error_key] for r in front], linestyle="--",
                    color="black", marker="*", markersize=12, label="Pareto front")
        ax.set_xscale("log")
        ax.set_title(f"view: {view}")
        ax.set_xlabel("time: preparation + render (s)")
        ax.set_ylabel("shading-normal error, mean (degrees)")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    figure.tight_layout()
    atomic_write(path, lambda tmp: figure.savefig(tmp, dpi=100, format="png"))
    plt.close(figure)


def write_report(out_dir, report, reference_tiles=None, tiles=None):
    """Write the four report files into `out_dir`; returns the path of report.md."""
    os.makedirs(out_dir, exist_ok=True)
    write_text(os.path.join(out_dir, "report.json"), json.dumps(_json_safe(report), indent=2) + "\n")
    md_path = os.path.join(out_dir, "report.md")
    write_text(md_path, markdown(report))
    write_accuracy_plot(os.path.join(out_dir, "accuracy_vs_time.png"), report["results"])
    if reference_tiles is not None:
        write_contact_sheet(os.path.join(out_dir, "contact_sheet.png"), reference_tiles, tiles or [])
        write_technique_strip(os.path.join(out_dir, "techniques.png"), reference_tiles, tiles or [])
    return md_path
