"""The checked-in stubs under src/stirl/v1 are what scripts/gen_proto.sh makes from
../proto/stirl/v1/jobs.proto today: a change to the proto without a regeneration fails
here (as worker-py/tests/test_proto_drift.py does for the worker's copy)."""

from __future__ import annotations

import filecmp
import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CHECKED_IN = ROOT / "src" / "stirl" / "v1"


def tree(base: Path) -> list[str]:
    return sorted(
        str(p.relative_to(base))
        for p in base.rglob("*")
        if p.is_file() and "__pycache__" not in p.parts
    )


@pytest.mark.skipif(
    importlib.util.find_spec("grpc_tools") is None,
    reason="grpcio-tools is not installed (pip install -e './client-py[dev]')",
)
def test_checked_in_stubs_match_the_proto(tmp_path):
    env = dict(os.environ, PYTHON=sys.executable)
    subprocess.run(
        ["bash", str(ROOT / "scripts" / "gen_proto.sh"), str(tmp_path)],
        env=env,
        check=True,
        capture_output=True,
        text=True,
    )
    fresh = tmp_path / "stirl" / "v1"
    assert tree(fresh) == tree(CHECKED_IN)
    _, mismatch, errors = filecmp.cmpfiles(fresh, CHECKED_IN, tree(fresh), shallow=False)
    assert not mismatch and not errors, (
        f"stubs drifted from ../proto: {mismatch + errors}; run scripts/gen_proto.sh"
    )


def test_the_stubs_are_the_stirl_v1_package():
    from stirl.v1 import jobs_pb2, jobs_pb2_grpc

    assert jobs_pb2.DESCRIPTOR.package == "stirl.v1" and jobs_pb2_grpc.JobServiceStub
