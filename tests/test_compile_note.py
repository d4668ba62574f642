"""The first-compile estimate: one source (voxtaichi.runtime), measured on the machine that runs
it once it has compiled there (a first kernel call of COMPILED_AFTER_S or more), the recorded
range before that."""

import json
import time

from voxtaichi import runtime


def test_the_note_gives_the_range_until_this_machine_has_measured_a_compile(tmp_path, monkeypatch):
    monkeypatch.setenv(runtime.CACHE_ENV, str(tmp_path))
    assert runtime.compile_note() == ("the first run compiles the simulator's kernels: 5 to 20 s "
                                      "on 2 cores, then cached on disk")
    with runtime.first_call("forward", ("test", "fast")):
        pass                                            # a cached load: quick, not recorded
    assert not (tmp_path / runtime.COMPILE_RECORD).exists()
    monkeypatch.setattr(runtime, "COMPILED_AFTER_S", 0.05)
    with runtime.first_call("forward", ("test", "slow")):
        time.sleep(0.12)                                # a compile
    with runtime.first_call("forward", ("test", "slow")):
        time.sleep(0.3)                                 # the same kernels again: not timed
    record = json.loads((tmp_path / runtime.COMPILE_RECORD).read_text())
    assert 0.1 <= record["forward"]["seconds"] < 0.3 and record["forward"]["date"]
    note = runtime.compile_note()
    assert note.startswith("the first run compiles the simulator's kernels: 0 s when this "
                           f"machine last did ({record['forward']['date']})")
    assert "15 to 60 s" in runtime.compile_note("differentiable")     # not measured yet


def test_an_unwritable_cache_leaves_the_range(tmp_path, monkeypatch):
    blocked = tmp_path / "file"
    blocked.write_text("not a folder")
    monkeypatch.setenv(runtime.CACHE_ENV, str(blocked))
    monkeypatch.setattr(runtime, "COMPILED_AFTER_S", 0.0)
    with runtime.first_call("forward", ("test", "unwritable")):
        pass
    assert "5 to 20 s" in runtime.compile_note()
