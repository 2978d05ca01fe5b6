"""The processing queue (`pose.process`): folders of sessions, skip-if-unchanged, failures."""

from __future__ import annotations

from pathlib import Path

import pytest

from _pose_synth import write_synth_session
from roshi_engine.errors import RoshiError
from roshi_engine.pose.methods import MethodConfig
from roshi_engine.pose.process import (exit_code, expand_sessions, parse_params,
                                       process_sessions)

CHAIN = MethodConfig(params={"root_source": "chain"})


@pytest.fixture(scope="module")
def folder(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("takes")
    write_synth_session(root / "a_take", duration_s=2.0)
    write_synth_session(root / "b_take", duration_s=2.0, seed=2)
    write_synth_session(root / "c_nocal", duration_s=2.0, calibrate=False)
    (root / "not_a_session").mkdir()
    return root


def test_expand_sessions(folder: Path, tmp_path: Path) -> None:
    got = expand_sessions([folder, folder / "a_take", tmp_path / "missing", tmp_path])
    names = [g.name if isinstance(g, Path) else "error" for g in got]
    assert names == ["a_take", "b_take", "c_nocal", "error", "error"]


def test_queue_skip_force_and_failures(folder: Path) -> None:
    seen = []
    out = process_sessions([folder], "imu-naive", on_progress=lambda *a: seen.append(a))
    assert [o.status for o in out] == ["done", "done", "input_error"]
    assert "roshi calibrate" in out[2].message and out[2].line().startswith("input error")
    assert exit_code(out) == 1
    assert out[0].result_path == folder / "a_take" / "pose" / "imu-naive" / "pose.npz"
    assert out[0].real_time_factor is not None and out[0].frames == 61
    assert {a[0] for a in seen} == {0, 1, 2} and all(a[1] == 3 for a in seen)
    # unchanged inputs and params: skipped
    again = process_sessions([folder / "a_take", folder / "b_take"], "imu-naive")
    assert [o.status for o in again] == ["skipped", "skipped"] and exit_code(again) == 0
    # --force, or other params: run again
    forced = process_sessions([folder / "a_take"], "imu-naive", force=True)
    assert forced[0].status == "done"
    other = process_sessions([folder / "a_take"], "imu-naive",
                             MethodConfig(params={"contact_speed_mps": 0.5}))
    assert other[0].status == "done"
    back = process_sessions([folder / "a_take"], "imu-naive")
    assert back[0].status == "done"  # params changed back: the saved result is the other one


def test_changed_inputs_reprocess(tmp_path: Path) -> None:
    take = write_synth_session(tmp_path / "s", duration_s=2.0)
    assert process_sessions([take.path], "imu-root", CHAIN)[0].status == "done"
    assert process_sessions([take.path], "imu-root", CHAIN)[0].status == "skipped"
    # a new calibration version (other mounts) changes the bones: processed again
    from _pose_synth import _calibration_result
    import numpy as np
    from roshi_engine.calibration.store import add_version
    add_version(take.path, _calibration_result({t: np.eye(3) for t in range(1, 10)},
                                               take.R_Wp_Wi), method="pose")
    assert process_sessions([take.path], "imu-root", CHAIN)[0].status == "done"


def test_all_input_errors_exit_2(folder: Path, tmp_path: Path) -> None:
    out = process_sessions([folder / "c_nocal", tmp_path / "nope"], "imu-naive")
    assert [o.status for o in out] == ["input_error", "input_error"] and exit_code(out) == 2


def test_unexpected_failure_does_not_stop_queue(folder: Path, monkeypatch) -> None:
    import roshi_engine.pose.methods.imu_baselines as ib
    calls = []
    real = ib.run_imu_naive

    def flaky(inputs, config):
        calls.append(inputs.session_dir)
        if len(calls) == 1:
            raise ZeroDivisionError("boom")
        return real(inputs, config)

    monkeypatch.setitem(ib.METHODS, "imu-naive", flaky)
    out = process_sessions([folder / "a_take", folder / "b_take"], "imu-naive", force=True)
    assert [o.status for o in out] == ["failed", "done"] and exit_code(out) == 1
    assert "ZeroDivisionError: boom" in out[0].message and "Traceback" in out[0].detail


def test_cancel_stops_the_queue(folder: Path) -> None:
    out = process_sessions([folder / "a_take", folder / "b_take"], "imu-naive",
                           MethodConfig(cancel=lambda: True), force=True)
    assert [o.status for o in out] == ["cancelled", "cancelled"]


def test_unknown_method_and_params() -> None:
    with pytest.raises(RoshiError, match="unknown pose method"):
        process_sessions([], "nope")
    assert parse_params(["a=1", "b=chain", "c=[1, 2]", "d=x=y"]) == {
        "a": 1, "b": "chain", "c": [1, 2], "d": "x=y"}
    with pytest.raises(RoshiError, match="KEY=VALUE"):
        parse_params(["novalue"])
