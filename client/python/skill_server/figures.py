"""The paper's Figures 5-11 drawn with matplotlib from the JSON that the C++ programs export.

    python3 -m skill_server.figures --data DIR/figures/data --out DIR/figures
    python3 client/python/skill_server/figures.py --data ... --out ...   (the same, as a script)

reads figN.json (written by ``skill-paper``; ``skillctl segment --json`` gives Figure 6's data for any recording)
and writes figN.png and figN.svg for every figure whose data is there, and index.json listing them with their
titles (what ``skillctl report`` shows). Needs Debian's python3-matplotlib; without it, exits 3 saying so.
"""

import argparse
import json
import math
import os
import sys
import textwrap

try:
    import matplotlib

    matplotlib.use("Agg")  # files only, no display
    import matplotlib.pyplot as plt
    from matplotlib.patches import Ellipse, Polygon
except ImportError as error:  # the C++ callers tell a person what to install from the exit status
    _NO_MATPLOTLIB = error
else:
    _NO_MATPLOTLIB = None

# Exit status when matplotlib cannot be imported (skill-paper and skillctl report say so and go on without figures).
EXIT_NO_MATPLOTLIB = 3

PHASE_COLOURS = {"approach-pick": "#e6b800", "arrive-place": "#ff8000", "withdraw": "#2ca02c"}
PEG_COLOURS = ["tab:blue", "tab:orange", "tab:green", "tab:red"]
AXES = "xyz"


def _load(data_dir, name):
    path = os.path.join(data_dir, name)
    if not os.path.exists(path):
        return None
    with open(path) as f:
        return json.load(f)


def _column(rows, k):
    return [r[k] for r in rows]


FORMATS = ["png", "svg"]  # what _save writes; --formats png leaves the SVG out (skillctl report embeds PNG only)


def _save(fig, out_dir, name):
    fig.savefig(os.path.join(out_dir, name + ".png"), dpi=110)
    if "svg" in FORMATS:
        fig.savefig(os.path.join(out_dir, name + ".svg"))
    plt.close(fig)


def _shade_phases(ax, phases, alpha=0.18):
    for p in phases:
        ax.axvspan(p["start_index"], p["end_index"], color=PHASE_COLOURS[p["name"]], alpha=alpha, lw=0,
                   label=p["name"])


def figure5(d, out_dir):
    fig = plt.figure(figsize=(12, 4.5))
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    raw, pre = d["raw"], d["preprocessed"]
    ax.plot(_column(raw, 0), _column(raw, 1), _column(raw, 2), color="tab:blue", lw=0.8, label="raw (as tracked)")
    ax.plot(_column(pre, 0), _column(pre, 1), _column(pre, 2), color="tab:red", lw=1.5, label="preprocessed")
    ax.scatter([pre[0][0]], [pre[0][1]], [pre[0][2]], color="k", marker="o", s=30, label="initial point")
    ax.scatter([pre[-1][0]], [pre[-1][1]], [pre[-1][2]], color="k", marker="s", s=30, label="final point")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    ax.legend(fontsize=7, loc="upper left")
    for k in range(3):
        a = fig.add_subplot(3, 2, 2 * k + 2)
        a.plot(d["raw_t"], _column(raw, k), color="tab:blue", lw=0.8)
        a.plot(d["preprocessed_t"], _column(pre, k), color="tab:red", lw=1.2)
        a.set_ylabel(AXES[k] + " (m)")
        if k == 2:
            a.set_xlabel("t (s)")
    fig.suptitle(d["title"], fontsize=10)
    fig.tight_layout()
    _save(fig, out_dir, "fig5")


def figure6(d, out_dir):
    fig = plt.figure(figsize=(12, 5))
    ax = fig.add_subplot(1, 2, 1)
    v = d["speed"]
    steps = list(range(len(v)))
    _shade_phases(ax, d["phases"])
    ax.plot(steps, v, color="k", lw=1.2, label="normalised squared speed")
    ax.axhline(d["threshold"], color="k", ls="--", lw=0.8, label="threshold %.2g" % d["threshold"])
    ax.plot(d["local_minima"], [v[i] for i in d["local_minima"]], "o", color="red", ms=5, label="local minima")
    ax.plot(d["eliminated_minima"], [v[i] for i in d["eliminated_minima"]], "x", color="grey", ms=8, mew=2,
            label="eliminated minima")
    ax.plot(d["intersections"], [d["threshold"]] * len(d["intersections"]), "*", color="red", ms=10,
            label="intersections")
    ax.plot(d["chosen"], [v[i] for i in d["chosen"]], "D", mfc="none", mec="blue", ms=9, mew=1.5,
            label="chosen points")
    for i, b in enumerate(d["truth_boundaries"]):
        ax.axvline(b, color="purple", ls=":", lw=1, label="truth" if i == 0 else None)
    ax.set_xlabel("normalised step")
    ax.set_ylabel("normalised squared speed")
    ax.set_title("Algorithm 1 (phases after refinement shaded)", fontsize=9)
    handles, labels = ax.get_legend_handles_labels()
    seen = {}
    for h, l in zip(handles, labels):
        seen.setdefault(l, h)
    ax.legend(seen.values(), seen.keys(), fontsize=7)
    ax3 = fig.add_subplot(1, 2, 2, projection="3d")
    x = d["preprocessed"]
    for p in d["phases"]:
        seg = x[p["start_index"]:p["end_index"] + 1]
        ax3.plot(_column(seg, 0), _column(seg, 1), _column(seg, 2), color=PHASE_COLOURS[p["name"]], lw=2,
                 label=p["name"])
        ax3.scatter([seg[0][0]], [seg[0][1]], [seg[0][2]], color=PHASE_COLOURS[p["name"]], marker="o", s=25)
        ax3.scatter([seg[-1][0]], [seg[-1][1]], [seg[-1][2]], color=PHASE_COLOURS[p["name"]], marker="s", s=25)
    ax3.plot(_column(x, 0), _column(x, 1), _column(x, 2), color="grey", lw=0.5)
    ax3.set_xlabel("x (m)")
    ax3.set_ylabel("y (m)")
    ax3.set_zlabel("z (m)")
    ax3.set_title("segmented trajectory (start o, end square)", fontsize=9)
    ax3.legend(fontsize=7)
    fig.suptitle(d["title"], fontsize=10)
    fig.tight_layout()
    _save(fig, out_dir, "fig6")


def _ellipse(ax, mean, cov, colour):
    a, b, c = cov[0][0], cov[0][1], cov[1][1]
    tr, det = a + c, a * c - b * b
    l1 = tr / 2 + math.sqrt(max(tr * tr / 4 - det, 0.0))
    l2 = tr / 2 - math.sqrt(max(tr * tr / 4 - det, 0.0))
    angle = math.degrees(math.atan2(l1 - a, b)) if abs(b) > 1e-15 else (0.0 if a >= c else 90.0)
    ax.add_patch(Ellipse((mean[0], mean[1]), 2 * math.sqrt(max(l1, 0)), 2 * math.sqrt(max(l2, 0)), angle=angle,
                         fc=colour, ec=colour, alpha=0.25, lw=1))


def figure7(d, out_dir):
    phases = d["phases"]
    fig, axes = plt.subplots(3, len(phases), figsize=(13, 8.5), squeeze=False)
    for j, p in enumerate(phases):
        for k in range(3):
            ax = axes[k][j]
            for i, demo in enumerate(p["demonstrations"]):
                ax.plot(demo["t"], _column(demo["x"], k), color="0.7", lw=0.7, label="demonstrations" if i == 0 else None)
            for comp in p["gmm"]:
                m, c = comp["mean"], comp["covariance"]
                _ellipse(ax, [m[0], m[1 + k]], [[c[0][0], c[0][1 + k]], [c[1 + k][0], c[1 + k][1 + k]]], "tab:purple")
            mean = _column(p["gmr_mean"], k)
            sd = _column(p["gmr_sd"], k)
            ax.fill_between(p["gmr_t"], [m - 2 * s for m, s in zip(mean, sd)], [m + 2 * s for m, s in zip(mean, sd)],
                            color="tab:red", alpha=0.2, lw=0, label="GMR 2-sd band")
            ax.plot(p["gmr_t"], mean, color="tab:red", lw=1.6, label="GMR mean")
            ax.plot(p["gmr_t"], _column(p["dmp"], k), color="tab:blue", ls="--", lw=1.4, label="DMP reproduction")
            if k == 0:
                ax.set_title("%s (K = %d, %d basis functions)" % (p["phase"], p["k"], p["basis_functions"]), fontsize=9)
            if j == 0:
                ax.set_ylabel(AXES[k] + " (m)")
            if k == 2:
                ax.set_xlabel("t (s)")
    axes[0][0].legend(fontsize=7)
    fig.suptitle(d["title"], fontsize=10)
    fig.tight_layout()
    _save(fig, out_dir, "fig7")


def figure8(d, data_dir, out_dir):
    import matplotlib.image as mpimg
    ops = d["operations"]
    fig, axes = plt.subplots(2, len(ops), figsize=(3 * len(ops), 6.4), squeeze=False)
    for j, op in enumerate(ops):
        for r, name in enumerate(["pre_pick", "peg_in_hole"]):
            ax = axes[r][j]
            o = op[name]
            img = mpimg.imread(os.path.join(data_dir, o["image"]))
            mask = mpimg.imread(os.path.join(data_dir, o["mask"]))
            if img.ndim == 3:
                img = img[:, :, :3].copy()
                dim = mask < 0.5
                img[dim] = img[dim] * 0.35  # outside the feature mask: dimmed
            ax.imshow(img, cmap="gray" if img.ndim == 2 else None)
            ax.plot([o["centre"][0]], [o["centre"][1]], "+", color="yellow", ms=14, mew=2)
            ax.set_title("op %d %s (%dx%d)" % (op["operation"], name.replace("_", "-"), img.shape[1], img.shape[0]),
                         fontsize=8)
            ax.set_xticks([])
            ax.set_yticks([])
    fig.suptitle(d["title"] + "; outside the mask dimmed, + the goal centre", fontsize=9)
    fig.tight_layout()
    _save(fig, out_dir, "fig8")


def figure9(d, data_dir, out_dir):
    import matplotlib.image as mpimg
    img = mpimg.imread(os.path.join(data_dir, d["image"]))
    fig, ax = plt.subplots(figsize=(12, 7))
    ax.imshow(img)
    for g in d["goals"]:
        colour = PEG_COLOURS[(g["operation"] - 1) % 4]
        for name, marker in (("pick", "o"), ("place", "+")):
            r = g[name]
            if r["outline"]:
                ax.add_patch(Polygon(r["outline"], closed=True, fill=False, ec=colour, lw=1.5,
                                     ls="-" if name == "pick" else "--"))
            ax.plot([r["truth_pixel"][0]], [r["truth_pixel"][1]], "x", color="white", ms=8, mew=1.5)
            if r["found"]:
                ax.plot([r["pixel"][0]], [r["pixel"][1]], marker, color=colour, ms=9, mew=2, mfc="none")
                ax.annotate("%d %s: %d inliers / %d matches" % (g["operation"], name, r["inliers"], r["matches"]),
                            (r["pixel"][0], r["pixel"][1]), xytext=(8, -8), textcoords="offset points", color=colour,
                            fontsize=7, bbox=dict(fc="white", alpha=0.6, lw=0))
    ax.set_title(d["title"] + " (worst %.2f px; o pick, + place, x truth)" % d["worst_pixel_error"], fontsize=9)
    ax.set_xticks([])
    ax.set_yticks([])
    fig.tight_layout()
    _save(fig, out_dir, "fig9")


def figure10(d, out_dir):
    exps = [e for e in d["experiments"] if e["planned"]]
    if not exps:
        return False
    chosen = [e for e in exps if e["experiment"] in (1, 6)] or exps[:2]
    fig = plt.figure(figsize=(6.5 * len(chosen), 6))
    for j, e in enumerate(chosen):
        ax = fig.add_subplot(1, len(chosen), j + 1, projection="3d")
        p = e["planned"]
        ax.plot(_column(p, 0), _column(p, 1), _column(p, 2), color="k", lw=1.0, label="planned")
        x = e["executed"]
        if len(x) >= 10:
            ax.plot(_column(x, 0), _column(x, 1), _column(x, 2), color="tab:cyan", lw=2.2, alpha=0.6,
                    label="executed (measured)")
        else:  # e.g. skill-paper --quick: the cell runs faster than skill-demo samples it
            ax.plot([], [], [], " ",
                    label="executed: only %d measured sample%s, not drawn" % (len(x), "" if len(x) == 1 else "s"))
        for i, (pick, place) in enumerate(zip(e["picks"], e["places"])):
            if pick is None or place is None:
                continue
            ax.scatter([pick[0]], [pick[1]], [pick[2]], color=PEG_COLOURS[i], marker="o", s=40)
            ax.scatter([place[0]], [place[1]], [place[2]], color=PEG_COLOURS[i], marker="+", s=80)
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_zlabel("z (m)")
        ax.set_title("experiment %d" % e["experiment"], fontsize=9)
        ax.legend(fontsize=7)
    fig.suptitle("\n".join(textwrap.wrap(d["title"], 150)), fontsize=9)
    fig.tight_layout()
    _save(fig, out_dir, "fig10")
    return True


def figure11(d, out_dir):
    fig, axes = plt.subplots(2, 1, figsize=(11, 6.5), sharex=True, gridspec_kw={"height_ratios": [3, 1]})
    ax = axes[0]
    v = d["speed"]
    ax.plot(range(len(v)), v, color="k", lw=1.2, label="normalised squared speed")
    ax.axhline(d["threshold"], color="k", ls="--", lw=0.8, label="threshold")
    ax.plot(d["rising_edges"], [v[i] for i in d["rising_edges"]], "*", color="red", ms=10, label="ZCV rising edges")
    ax.plot(d["falling_edges"], [v[i] for i in d["falling_edges"]], "v", color="blue", ms=8, label="ZCV falling edges")
    for i, b in enumerate(d["truth_boundaries"]):
        ax.axvline(b, color="purple", ls=":", lw=1, label="truth" if i == 0 else None)
    ax.set_ylabel("normalised squared speed")
    ax.legend(fontsize=7)
    bars = axes[1]
    for row, (name, phases) in enumerate((("ZCV", d["zcv_phases"]), ("Algorithm 1", d["ours_phases"]))):
        for p in phases:
            bars.barh(row, p["end_index"] - p["start_index"], left=p["start_index"], color=PHASE_COLOURS[p["name"]],
                      edgecolor="k", height=0.6)
    for b in d["truth_boundaries"]:
        bars.axvline(b, color="purple", ls=":", lw=1)
    bars.set_yticks([0, 1])
    bars.set_yticklabels(["ZCV", "Algorithm 1"])
    bars.set_xlabel("normalised step (phases: approach-pick yellow, arrive-place orange, withdraw green)")
    fig.suptitle(d["title"], fontsize=10)
    fig.tight_layout()
    _save(fig, out_dir, "fig11")


def draw_all(data_dir, out_dir):
    """Draws every figure whose data is in data_dir; returns the list written to out_dir/index.json."""
    os.makedirs(out_dir, exist_ok=True)
    drawn = []
    simple = {"fig5": figure5, "fig6": figure6, "fig7": figure7, "fig11": figure11}
    with_images = {"fig8": figure8, "fig9": figure9}
    for name in ["fig5", "fig6", "fig7", "fig8", "fig9", "fig10", "fig11"]:
        d = _load(data_dir, name + ".json")
        if d is None:
            continue
        if name in simple:
            simple[name](d, out_dir)
        elif name in with_images:
            with_images[name](d, data_dir, out_dir)
        elif not figure10(d, out_dir):
            continue
        drawn.append({"name": name, "title": d["title"], "png": name + ".png",
                      "svg": name + ".svg" if "svg" in FORMATS else ""})
    with open(os.path.join(out_dir, "index.json"), "w") as f:
        json.dump({"figures": drawn}, f, indent=1)
    return drawn


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", required=True, help="the directory of figN.json")
    parser.add_argument("--out", required=True, help="where figN.png and figN.svg go")
    parser.add_argument("--formats", default="png,svg", help="png,svg (default) or png")
    args = parser.parse_args(argv)
    FORMATS[:] = [f for f in args.formats.split(",") if f]
    if FORMATS[:1] != ["png"] or not set(FORMATS) <= {"png", "svg"}:
        parser.error("--formats: %r, expected png,svg or png" % args.formats)
    if _NO_MATPLOTLIB is not None:
        print("%s: no matplotlib (%s); Debian: apt-get install python3-matplotlib" % (sys.executable, _NO_MATPLOTLIB),
              file=sys.stderr)
        return EXIT_NO_MATPLOTLIB
    drawn = draw_all(args.data, args.out)
    for f in drawn:
        print("%s: %s" % (f["png"], f["title"]))
    if not drawn:
        print("no figure data in %s" % args.data, file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
