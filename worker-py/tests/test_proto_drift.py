import filecmp
import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CHECKED_IN = ROOT / "src" / "stirl_worker" / "proto"


def tree(base: Path) -> list[str]:
    return sorted(
        str(p.relative_to(base))
        for p in base.rglob("*")
        if p.is_file() and "__pycache__" not in p.parts
    )


@pytest.mark.skipif(
    importlib.util.find_spec("grpc_tools") is None,
    reason="grpcio-tools is not installed (pip install -e '.[dev]')",
)
def test_checked_in_stubs_match_the_protos(tmp_path):
    env = dict(os.environ, PYTHON=sys.executable)
    subprocess.run(
        ["bash", str(ROOT / "scripts" / "gen_proto.sh"), str(tmp_path)],
        env=env,
        check=True,
        capture_output=True,
        text=True,
    )
    assert tree(tmp_path) == tree(CHECKED_IN)
    match, mismatch, errors = filecmp.cmpfiles(tmp_path, CHECKED_IN, tree(tmp_path), shallow=False)
    assert not mismatch and not errors, (
        f"stubs drifted from ../proto: {mismatch + errors}; run scripts/gen_proto.sh"
    )


def test_stubs_import_as_a_package():
    from stirl_worker.proto.stirl.v1 import worker_pb2, worker_pb2_grpc

    assert worker_pb2_grpc.WorkerServiceStub
    assert worker_pb2.DESCRIPTOR.package == "stirl.v1"
