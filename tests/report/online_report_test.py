"""Verifies `skillctl report` online against the real skill-server process: for a stored skill, its quality report
as tables (per-phase K, basis count, reproduction error; every demonstration used or refused with its reason) and
Figures 5-7 drawn from the stored skill and demonstrations; for a task, its operations and Figure 8; for a stored
plan, each execution's outcome per operation and the note that Figure 10 cannot be drawn from what is stored.
Without matplotlib the page says so and the command succeeds; unknown names exit 2 with the server's NOT_FOUND;
--results with --skill is a usage error (exit 2). Where Chromium is installed the skill page is opened in it
(report_browser_test.check_page: no console error, every image loaded, a screenshot saved in OUT_DIR).

    SKILL_BINARY_DIR=build/release PYTHONPATH=build/release/python \\
        /usr/bin/python3 tests/report/online_report_test.py OUT_DIR
"""

import os
import shutil
import subprocess
import sys
import tempfile
import unittest
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "server"))
sys.path.insert(0, str(HERE))

import python_client_test as harness  # noqa: E402  (its server start, synthetic task and goals)
import report_browser_test  # noqa: E402
import skill_client  # noqa: E402
from skill_client import skill_pb2  # noqa: E402

OUT = Path(sys.argv.pop(1) if len(sys.argv) > 1 else tempfile.mkdtemp(prefix="online_report_"))
SKILLCTL = harness.SKILLCTL
SKILL = "report-peg"


def has_matplotlib() -> bool:
    return subprocess.run(["/usr/bin/python3", "-c", "import matplotlib"], stderr=subprocess.DEVNULL).returncode == 0


class OnlineReportTest(unittest.TestCase):
    @classmethod
    def setUpClass(cls) -> None:
        OUT.mkdir(parents=True, exist_ok=True)
        cls.dir = Path(tempfile.mkdtemp(prefix="skill_online_report_test_"))
        cls.addClassCleanup(shutil.rmtree, cls.dir, ignore_errors=True)
        cls.server, cls.address = harness.start_server(cls.dir / "data")
        cls.addClassCleanup(cls.stop_server)
        cls.token = (cls.dir / "data" / "operator.token").read_text().strip()
        demos = cls.dir / "demos"
        subprocess.run([str(SKILLCTL), "simulate", "demos", "--count", "6", "--seed", "2", "--out", str(demos)],
                       check=True, stdout=subprocess.DEVNULL)
        # One recording the quality gates refuse: a movement of 0.6 s (the gate: at least 1 s).
        short = demos / "short.csv"
        short.write_text("t,x,y,z\n" + "".join("%.3f,%.4f,-0.1,0.1\n" % (0.06 * i, 0.25 + 0.005 * i) for i in range(11)))
        files = sorted(str(p) for p in demos.glob("demo_*.csv")) + [str(short)]
        cls.online(["demo", "upload", SKILL] + files, check=True)
        cls.online(["skill", "learn", SKILL], check=True)

    @classmethod
    def stop_server(cls) -> None:
        harness.stop_server(cls.server)

    @classmethod
    def online(cls, args, check=False) -> subprocess.CompletedProcess:
        env = {k: v for k, v in os.environ.items() if k not in ("SKILL_SERVER", "SKILL_TOKEN")}
        run = subprocess.run([str(SKILLCTL), "--server", cls.address, "--token", cls.token] + list(args),
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, timeout=120, env=env)
        if check:
            assert run.returncode == 0, "skillctl %s exited %d:\n%s" % (" ".join(args), run.returncode, run.stderr)
        return run

    def test_skill_page_has_the_quality_report_and_figures_5_to_7(self) -> None:
        """Verifies the skill page: the per-phase quality table (three phases, K and basis counts as GetSkill stores
        them), every demonstration offered with used/refused and the reason, and Figures 5, 6 and 7 embedded (where
        matplotlib is installed); then opens it in headless Chromium where that is installed."""
        page = OUT / "skill.html"
        run = self.online(["report", "--skill", SKILL, "--out", str(page)])
        self.assertEqual(run.returncode, 0, run.stderr)
        html = page.read_text()
        self.assertIn('<table id="quality">', html)
        with skill_client.connect(self.address, self.token) as client:
            skill = client.get_skill(SKILL)
        quality = html[html.index('<table id="quality">'):]
        quality = quality[:quality.index("</table>")]
        self.assertEqual(quality.count("<tr>"), 4)  # the header and three phases
        for primitive in skill.primitives:
            r = primitive.report
            self.assertIn("</td><td>%d</td><td>%d</td><td>%d</td>" % (r.chosen_k, r.aligned_steps, r.basis_count),
                          quality)
        self.assertIn("6 of 7 offered used, 1 refused", html)
        refused = [v for v in skill.report.verdicts if not v.used]
        self.assertEqual(len(refused), 1)
        self.assertIn(refused[0].reason, html)
        self.assertIn("<td>no</td>", html)
        if not has_matplotlib():
            print("figures not checked: /usr/bin/python3 has no matplotlib (Debian python3-matplotlib)")
            self.assertIn('id="figures-not-drawn"', html)
            return
        for figure in ("fig5", "fig6", "fig7"):
            self.assertIn('<figure id="%s">' % figure, html)
        self.assertEqual(html.count("data:image/png;base64,"), 3)
        self.assertIn("Wrote %s (3 figures" % page, run.stdout)
        if shutil.which("chromium") is None:
            print("browser check skipped: chromium is not installed (Debian package chromium)")
            return
        images = report_browser_test.check_page(str(page), str(OUT / "skill.png"))
        self.assertEqual(images, 3)

    def test_without_matplotlib_the_page_says_so_and_keeps_the_tables(self) -> None:
        """Verifies that a Python without matplotlib (here /usr/bin/python3 -S: no site packages) leaves the figures
        out with a note naming the package to install, and that the command still succeeds with the tables."""
        python = self.dir / "python-without-site"
        python.write_text('#!/bin/sh\nexec /usr/bin/python3 -S "$@"\n')
        python.chmod(0o755)
        page = self.dir / "no-figures.html"
        run = self.online(["report", "--skill", SKILL, "--python", str(python), "--out", str(page)])
        self.assertEqual(run.returncode, 0, run.stderr)
        html = page.read_text()
        self.assertIn('<table id="quality">', html)
        self.assertIn('id="figures-not-drawn"', html)
        self.assertIn("has no matplotlib (Debian: apt-get install python3-matplotlib)", html)
        self.assertNotIn("data:image/png", html)
        self.assertIn("no matplotlib", run.stderr)

    def test_task_and_execution_pages(self) -> None:
        """Verifies the task page (one row per operation, Figure 8 where matplotlib is installed) and the execution
        page of a stored plan (outcome, seconds and reason per operation; Figure 10 named as not drawable from what
        the server stores); an unknown execution of the plan is NOT_FOUND (exit 2)."""
        with skill_client.connect(self.address, self.token) as client:
            client.import_task(harness.synthetic_task_json())
            header, _ = client.plan_task(harness.TASK, SKILL, goals=harness.GOALS, dt=0.05, store=True)
            report = skill_pb2.ExecutionReport(plan_id=header.plan_id, cell="cell-7")
            for i in range(4):
                failed = i == 2
                report.operations.add(operation=i + 1, seconds=8.0 + i, reason="jammed" if failed else "",
                                      outcome=skill_pb2.OUTCOME_FAILED if failed else skill_pb2.OUTCOME_SUCCEEDED)
            stored = client.stub.ReportExecution(report, metadata=(("authorization", "Bearer " + self.token),))

        page = OUT / "task.html"
        run = self.online(["report", "--task", harness.TASK, "--out", str(page)])
        self.assertEqual(run.returncode, 0, run.stderr)
        html = page.read_text()
        operations = html[html.index('<table id="operations">'):]
        self.assertEqual(operations[:operations.index("</table>")].count("<tr>"), 5)
        self.assertIn("(916.0, 516.0)", operations)  # operation 1's pick, as stored
        if has_matplotlib():
            self.assertIn('<figure id="fig8">', html)

        page = OUT / "execution.html"
        run = self.online(["report", "--plan", header.plan_id, "--execution", str(stored.id), "--out", str(page)])
        self.assertEqual(run.returncode, 0, run.stderr)
        html = page.read_text()
        self.assertIn("Cell cell-7", html)
        self.assertIn("3 of 4 operations succeeded", html)
        self.assertIn("<td>3</td><td>failed</td><td>10.00</td><td class=\"text\">jammed</td>", html)
        self.assertIn('id="figure10-not-drawn"', html)

        missing = self.online(["report", "--plan", header.plan_id, "--execution", str(stored.id + 100), "--out",
                               str(self.dir / "x.html")])
        self.assertEqual(missing.returncode, 2, missing.stderr)
        self.assertIn("skillctl: error: NOT_FOUND: execution %d not found" % (stored.id + 100), missing.stderr)

    def test_unknown_names_and_usage_errors_exit_2(self) -> None:
        """Verifies that an unknown skill, task or plan gets the server's NOT_FOUND message and exit 2, and that
        mixing the offline --results with --skill, or --execution without --plan, is a usage error (exit 2)."""
        out = str(self.dir / "x.html")
        for args, message in ((["--skill", "no-such-skill"], "NOT_FOUND: skill 'no-such-skill' not found"),
                              (["--task", "no-such-task"], "NOT_FOUND: task 'no-such-task'"),
                              (["--plan", "no-such-plan"], "NOT_FOUND: plan 'no-such-plan' not found")):
            run = self.online(["report"] + args + ["--out", out])
            self.assertEqual(run.returncode, 2, run.stderr)
            self.assertIn("skillctl: error: " + message, run.stderr)
        self.assertFalse(os.path.exists(out))
        for args, message in ((["--results", str(self.dir), "--skill", SKILL], "--results excludes --skill"),
                              (["--execution", "1"], "--execution requires --plan"),
                              ([], "--results (offline) or --skill, --task or --plan (online) is required")):
            run = self.online(["report"] + args + ["--out", out])
            self.assertEqual(run.returncode, 2, run.stderr)
            self.assertIn("skillctl: error: " + message, run.stderr)


if __name__ == "__main__":
    unittest.main()
