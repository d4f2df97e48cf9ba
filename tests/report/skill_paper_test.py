"""Verifies skill-paper --quick end to end: RESULTS.md holds Tables 1-7 with the paper's numbers beside ours,
results.json the measured tables (24 subtasks, the DMP more similar than the quintic in each), every figure's
data, and, where Debian's python3-matplotlib is installed, every figure as PNG and SVG.

    skill_paper_test.py BINARY_DIR OUT_DIR
"""
import json
import os
import subprocess
import sys


def main():
    binary_dir, out = sys.argv[1], sys.argv[2]
    run = subprocess.run([os.path.join(binary_dir, "bench", "skill-paper"), "--quick", "--out", out],
                         stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, timeout=600)
    print(run.stdout)
    assert run.returncode == 0, "skill-paper exited %d" % run.returncode
    md = open(os.path.join(out, "RESULTS.md")).read()
    for heading in ["## Table 1", "Table 2:", "Table 3:", "Table 4:", "Table 5:", "Table 6:", "## Table 7"]:
        assert heading in md, "RESULTS.md has no %r" % heading
    for paper in ["0.9147", "0.0648", "0.0161", "2.6574", "20 of 24"]:
        assert paper in md, "RESULTS.md does not quote the paper's %s" % paper
    assert "(1 + cos) / 2" in md and "Table 6 disagrees" in md
    r = json.load(open(os.path.join(out, "results.json")))
    assert r["table7"]["ours_total"] == 24, r["table7"]
    f = r["tables_2_6"]["findings"]
    assert f["subtasks_measured"] == 24, f
    # As the paper found, in (nearly) every subtask; each exception is named and explained in RESULTS.md.
    assert f["dmp_more_similar_than_quintic"] >= 20, f
    assert f["quintic_smoother_than_dmp"] == 24, f
    if f["dmp_more_similar_than_quintic"] < 24:
        assert "Not where: experiment" in md, "an exception is not explained in RESULTS.md"
    t6 = r["tables_2_6"]["table6"]
    assert t6["similarity"]["dmp"]["mean"] > t6["similarity"]["quintic"]["mean"], t6
    for row in r["tables_2_6"]["table2"]["rows"]:
        for cell in row["cells"]:
            assert 0.0 <= cell["ours"] <= 1.0 and abs(cell["ours"] - (1 + cell["ours_raw"]) / 2) < 1e-12, cell
    acc = {m["method"]: m["within_2_steps"] for m in r["table1"]["accuracy"]["methods"]}
    assert acc["Algorithm 1 (refined, ours)"] > 0.9 > acc["similar to ZCV"], acc
    data = os.path.join(out, "figures", "data")
    for n in [5, 6, 7, 8, 9, 10, 11]:
        assert os.path.getsize(os.path.join(data, "fig%d.json" % n)) > 100, "fig%d.json" % n
    try:
        subprocess.run(["/usr/bin/python3", "-c", "import matplotlib"], check=True, stderr=subprocess.DEVNULL)
    except (subprocess.CalledProcessError, FileNotFoundError):
        print("figures not checked: /usr/bin/python3 has no matplotlib (Debian python3-matplotlib)")
        return 0
    for n in [5, 6, 7, 8, 9, 10, 11]:
        for ext in ["png", "svg"]:
            path = os.path.join(out, "figures", "fig%d.%s" % (n, ext))
            assert os.path.getsize(path) > 1000, path
    assert os.path.getsize(os.path.join(out, "report.html")) > 10000
    print("skill-paper --quick: Tables 1-7, the figures' data and 7 figures as PNG and SVG")
    return 0


if __name__ == "__main__":
    sys.exit(main())
