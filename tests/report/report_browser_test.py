"""Verifies skillctl report's page as a person would see it: opens OUT/report.html (written by skill-paper) in
headless Chromium, fails on any console error, script error or image that does not load, and saves a screenshot
beside it (OUT/report.png). Exits 77 (skipped, with the reason) where Chromium or the figures are absent.
online_report_test.py checks the online pages with check_page.

    report_browser_test.py OUT_DIR
"""
import os
import re
import shutil
import subprocess
import sys
import tempfile

# Runs first in the page: records console errors, script errors and resources that fail to load, then, once the
# page has loaded, every image that did not decode; writes them all into the DOM for --dump-dom to show.
CHECK = """<script>
window.__failures = [];
(function () {
  var error = console.error;
  console.error = function () { window.__failures.push('console.error: ' + Array.prototype.join.call(arguments, ' '));
                                error.apply(console, arguments); };
  window.addEventListener('error', function (e) {
    var t = e.target || {};
    window.__failures.push(t.tagName ? 'failed to load: ' + t.tagName + ' ' + (t.src || '').slice(0, 80)
                                     : 'script error: ' + e.message);
  }, true);
  window.addEventListener('load', function () {
    var images = document.images;
    for (var i = 0; i < images.length; i++) {
      if (!images[i].complete || images[i].naturalWidth === 0) window.__failures.push('image not loaded: ' + images[i].alt);
    }
    var p = document.createElement('pre');
    p.id = 'report-check';
    p.textContent = 'images=' + images.length + '\\nheight=' + document.documentElement.scrollHeight + '\\n' +
                    window.__failures.join('\\n');
    document.body.appendChild(p);
  });
})();
</script>"""


def chromium(args, profile):
    base = ["chromium", "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
            "--disable-background-networking", "--disable-component-update", "--disable-sync",
            "--user-data-dir=" + profile, "--enable-logging=stderr", "--v=0"]
    return subprocess.run(base + args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, timeout=120)


def check_page(page, shot):
    """Opens `page` in headless Chromium: asserts that every image loads and that nothing is logged as an error, and
    saves a screenshot to `shot`. Returns the number of images. Call only where chromium is installed."""
    with open(page) as f:
        html = f.read()
    figures = html.count("data:image/png;base64,")
    with tempfile.TemporaryDirectory() as tmp:
        checked = os.path.join(tmp, "checked.html")
        with open(checked, "w") as f:
            f.write(html.replace("<head>", "<head>\n" + CHECK, 1))
        profile = os.path.join(tmp, "profile")
        dom = chromium(["--virtual-time-budget=10000", "--dump-dom", "file://" + checked], profile)
        m = re.search(r'<pre id="report-check">(.*?)</pre>', dom.stdout, re.S)
        assert m, "no check result in the DOM (chromium exit %d):\n%s" % (dom.returncode, dom.stderr[-2000:])
        lines = [l for l in m.group(1).split("\n") if l]
        images = int(lines[0].split("=")[1])
        height = int(lines[1].split("=")[1])
        failures = lines[2:]
        console = [l for l in dom.stderr.splitlines() if "CONSOLE" in l and ("ERROR" in l or "error" in l)]
        assert images == figures, "the page shows %d images, the report embeds %d" % (images, figures)
        assert not failures, "failures in the page:\n" + "\n".join(failures)
        assert not console, "console errors:\n" + "\n".join(console)
        # The whole page (up to 16000 px), so that a person looking at the screenshot sees every figure.
        window = "--window-size=1300,%d" % min(max(height + 40, 800), 16000)
        run = chromium([window, "--hide-scrollbars", "--screenshot=" + shot, "file://" + page],
                       os.path.join(tmp, "profile2"))
        assert os.path.exists(shot) and os.path.getsize(shot) > 10000, "no screenshot:\n" + run.stderr[-2000:]
    return images


def main():
    out = sys.argv[1]
    if shutil.which("chromium") is None:
        print("SKIPPED: chromium is not installed (Debian package chromium; deploy/setup.sh installs it)")
        return 77
    page = os.path.join(out, "report.html")
    with open(page) as f:
        embedded = f.read().count("data:image/png;base64,")
    if embedded == 0:
        print("SKIPPED: the report has no figures (python3-matplotlib missing when skill-paper ran)")
        return 77
    shot = os.path.join(out, "report.png")
    images = check_page(page, shot)
    print("report.html: %d images loaded, no console error; screenshot %s" % (images, shot))
    return 0


if __name__ == "__main__":
    sys.exit(main())
