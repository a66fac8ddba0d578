"""`stirl run` (embedded mode): server, local workers, one job, summary, clean exit."""

from __future__ import annotations

from conftest import EXAMPLES, cli
from specs import edit_spec


def test_stirl_run_trains_a_job_and_shuts_everything_down(tmp_path):
    spec = tmp_path / "short.toml"
    spec.write_text(edit_spec(EXAMPLES / "sac" / "inverted_pendulum.toml", {"total_env_steps": 3000}))
    data = tmp_path / "data"
    done = cli(None, "run", str(spec), "--workers", "1", "--data-dir", str(data), timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    assert "succeeded" in done.stdout
    assert "env steps    3000 / 3000" in done.stdout
    run_dirs = list((data / "runs").iterdir())
    assert len(run_dirs) == 1 and (run_dirs[0] / "metrics.jsonl").stat().st_size > 0
    # A missing spec is a one-line error, before anything starts.
    again = cli(None, "run", str(tmp_path / "missing.toml"), "--data-dir", str(data))
    assert again.returncode == 1 and "cannot read" in again.stderr
