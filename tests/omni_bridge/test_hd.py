"""The ctypes declarations of the HD library, checked against the fake (the real headers'
signatures and constants)."""

import ctypes
import ctypes.util

import pytest

from omni_bridge import hd
from tests.support.fakehd import Control


@pytest.mark.process
def test_every_symbol_is_declared_with_its_types(fake_hd_lib):
    lib = hd.load(str(fake_hd_lib))
    for name, (restype, argtypes) in hd.SIGNATURES.items():
        fn = getattr(lib, name)
        assert fn.restype is restype and fn.argtypes == argtypes, name
    assert hd.SIGNATURES["hdScheduleAsynchronous"][0] is ctypes.c_ulong       # not a truncated int
    assert hd.SIGNATURES["hdGetError"][0] is hd.HDErrorInfo                   # by value
    assert ctypes.sizeof(hd.HDErrorInfo) == 12


@pytest.mark.process
def test_a_scheduler_handle_above_32_bits_survives(fake_hd_lib, tmp_path, monkeypatch):
    """The fake hands out handles above 2^32, as a 64-bit unsigned long may be: a restype
    of int would truncate them and hdUnschedule would miss."""
    monkeypatch.setenv("FAKEHD_CONTROL", str(tmp_path / "c"))
    ctl = Control(tmp_path / "c")
    lib = hd.load(str(fake_hd_lib))
    calls = []
    cb = hd.CALLBACK(lambda _u: calls.append(1) or hd.HD_CALLBACK_CONTINUE)
    h = lib.hdScheduleAsynchronous(cb, None, hd.HD_MAX_SCHEDULER_PRIORITY)
    assert h > 2**32
    lib.hdUnschedule(h)
    assert ctl.c.unscheduled == 1
    assert hd.drain_errors(lib) == []
    ctl.close()


@pytest.mark.process
def test_errors_drain_most_recent_first(fake_hd_lib, tmp_path, monkeypatch):
    monkeypatch.setenv("FAKEHD_CONTROL", str(tmp_path / "c"))
    ctl = Control(tmp_path / "c")
    lib = hd.load(str(fake_hd_lib))
    lib.hdInitDevice(b"no such device")
    lib.hdBeginFrame(7)
    errs = hd.drain_errors(lib)
    assert [e.errorCode for e in errs] == [hd.HD_BAD_HANDLE, hd.HD_DEVICE_FAULT]
    assert "0x0300" in hd.error_text(lib, errs[1])
    ctl.close()


@pytest.mark.process      # ctypes.util.find_library runs ldconfig (or cc) to find libm
def test_a_library_without_hd_symbols_is_refused(tmp_path):
    with pytest.raises(hd.HDLibraryError, match="not an OpenHaptics HD library"):
        hd.load(ctypes.util.find_library("m") or "libm.so.6")


@pytest.mark.parametrize("code, bit, fatal", [
    (hd.HD_EXCEEDED_MAX_FORCE, "FAULT_MAX_FORCE", False), (hd.HD_EXCEEDED_MAX_FORCE_IMPULSE, "FAULT_MAX_FORCE", False),
    (hd.HD_EXCEEDED_MAX_VELOCITY, "FAULT_MAX_VELOCITY", False), (hd.HD_WARM_MOTORS, "FAULT_MOTOR_TEMP", False),
    (hd.HD_COMM_ERROR, "FAULT_COMM", True), (hd.HD_DEVICE_FAULT, "FAULT_COMM", False),
    (hd.HD_COMM_CONFIG_ERROR, "FAULT_COMM", True), (hd.HD_FORCE_ERROR, "FAULT_COMM", False),
    (hd.HD_TIMER_ERROR, "FAULT_COMM", True), (hd.HD_SCHEDULER_FULL, "FAULT_COMM", True),
    (hd.HD_ILLEGAL_BEGIN, "FAULT_COMM", True), (hd.HD_INVALID_ENUM, "FAULT_COMM", True),
    (0x0999, "FAULT_COMM", False),                      # unknown: a device fault, reported
])
def test_hd_errors_map_to_the_protocols_fault_bits(code, bit, fatal):
    from omni_bridge.device import classify
    from omni_hil.protocol import wire

    assert classify([hd.HDErrorInfo(code, 0, 0)]) == (getattr(wire, bit), fatal)


@pytest.mark.parametrize("platform", ["win32", "darwin"])
def test_another_platform_than_linux_is_refused_in_one_line(monkeypatch, platform):
    """The servo tick is built and tested on Linux alone: elsewhere the bridge says so
    before it loads anything."""
    monkeypatch.setattr(hd.sys, "platform", platform)
    with pytest.raises(hd.HDLibraryError, match=f"omni-bridge runs on Linux only, not {platform}"):
        hd.load("/nonexistent/libHD.so")
    assert hd.default_library_name() == "libHD.so"
