"""The command line writes the image and the report, and refuses bad input."""

import json
import subprocess
import sys

import numpy as np

import mitsuba as mi

from timebound.cli import main
from conftest import SCENES


def test_render_writes_image_and_report(tmp_path, capsys):
    out, report = tmp_path / "img.exr", tmp_path / "report.json"
    code = main(["render", str(SCENES / "cornell-box.xml"), "--spp", "1", "-q",
                 "-o", str(out), "--report", str(report)])
    assert code == 0
    image = np.array(mi.Bitmap(str(out)))
    assert image.shape == (256, 256, 3) and np.isfinite(image).all() and image.mean() > 0
    data = json.loads(report.read_text())
    assert data["completed"] and data["rays"]["camera"] == 256 * 256
    assert "camera samples" in capsys.readouterr().out


def test_png_output_and_budget(tmp_path):
    out = tmp_path / "img.png"
    assert main(["render", str(SCENES / "two-spheres.xml"), "--budget", "0.3",
                 "--spp", "64", "-q", "-o", str(out)]) == 0
    assert out.stat().st_size > 1000


def test_reconstruct_option_reaches_the_render(tmp_path):
    out, report = tmp_path / "img.exr", tmp_path / "report.json"
    assert main(["render", str(SCENES / "cornell-box.xml"), "--spp", "2", "-q",
                 "--reconstruct", "filter", "-o", str(out), "--report", str(report)]) == 0
    assert json.loads(report.read_text())["reconstruction"] == "filter"


def test_every_reconstruction_is_offered():
    """The command line lists its choices without importing the renderer:
    they must be the methods reconstruction knows."""
    import argparse
    from timebound import reconstruct
    from timebound.cli import _add_render_options
    parser = argparse.ArgumentParser()
    _add_render_options(parser)
    action = next(a for a in parser._actions if a.dest == "reconstruct")
    assert tuple(action.choices) == reconstruct.METHODS


def test_bad_input_is_an_error_message_not_a_traceback(tmp_path):
    run = subprocess.run([sys.executable, "-m", "timebound", "render", "missing.xml"],
                         capture_output=True, text=True)
    assert run.returncode == 2
    assert "missing.xml" in run.stderr and "Traceback" not in run.stderr
    run = subprocess.run([sys.executable, "-m", "timebound", "render",
                          str(SCENES / "cornell-box.xml"), "--budget", "-3", "-o",
                          str(tmp_path / "x.exr")], capture_output=True, text=True)
    assert run.returncode == 2 and "budget" in run.stderr
