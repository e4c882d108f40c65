"""The main demo CLI at tiny size: it runs, prints a table, writes plots and a summary."""

import json

import pytest

from wbqp_jax import demo


def test_demo_quick(tmp_path, capsys):
    rc = demo.main(["--quick", "--behaviour", "stand", "--behaviour", "push", "--out", str(tmp_path), "--batch", "2"])
    assert rc == 0
    out = capsys.readouterr().out
    assert "push (QP)" in out and "push (joint PD)" in out and "stand" in out
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["stand"]["survival_rate"] == 1.0
    assert set(summary["push_sweep_qp"]["success_rate"]) <= {0.0, 0.5, 1.0}
    for name in ("stand_tracking.png", "stand_residuals.png", "stand_torques.png", "push_recovery.png"):
        assert (tmp_path / name).stat().st_size > 1000
    # either a video, or a plain statement why not
    assert (tmp_path / "demo.mp4").exists() or "no video" in out


def test_demo_rejects_bad_arguments():
    with pytest.raises(SystemExit):
        demo.main(["--batch", "0"])
    with pytest.raises(SystemExit):
        demo.main(["--behaviour", "fly"])
    with pytest.raises(SystemExit, match="humanoid30"):
        demo.main(["--robot", "/nonexistent.xml", "--quick"])
