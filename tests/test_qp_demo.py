"""The batched solver demo runs, verifies its sample and reports success."""

from wbqp_jax.qp import demo


def test_demo_small(capsys):
    rc = demo.main(["--batch", "32", "--chunk", "16", "--check", "4", "--form", "reduced"])
    out = capsys.readouterr().out
    assert rc == 0, out
    assert "status SOLVED" in out and "OK" in out
    assert "KKT check on 4 problems" in out
