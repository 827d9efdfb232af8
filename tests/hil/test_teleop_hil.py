"""Teleoperation through the runtime with the sensor node in its own process: written once, run twice.

The node is the container world (:mod:`sim.container._node`): the MuJoCo world on the wall clock, its
wrist sensor a ``SensorEmulator`` on the bus whose source is the world's live wrench (which moves with
the arm), its arm served over the authenticated loopback link.  The host (:mod:`sim.container._remote`)
reads the sensor with ``FTSensor``, runs ``TeleopLoop``, the signed haptic stream and the emulated device
in the strategy teacher's hand, and commands the arm across the link.

- ``virtual`` (the default run): the node in threads of this process, on python-can's virtual bus; the
  host in the test's thread.  Pulling the node is :meth:`WorldNode.kill`: from that instant nothing
  answers, on the bus or the link, as after a SIGKILL.
- ``vcan`` (marked ``vcan``, run by ``tools/vcan_tests.sh``): the node is ``python -m sim.container node
  --can socketcan:vcan0``, the host ``python -m sim.container remote --can socketcan:vcan0`` in another
  process; pulling the node is SIGKILL.  It runs in real time (marked ``realtime`` too), so
  ``tools/vcan_tests.sh`` leaves it out in the kernel it boots (in QEMU's software emulation the node
  answered the arm's requests later than the 0.5 s a real arm allows, both runs stopping on ARM_ERROR; in
  User-Mode Linux every system call costs about 0.2 ms); it runs where vcan0 is the host's own.
- ``multicast``: the same two processes on python-can's ``udp_multicast`` interface (a bus across
  processes without a kernel module), where it works: it needs ``msgpack`` (in the test extra) and
  multicast on loopback; skipped otherwise.
- each of the three again in lockstep (``-lockstep``): the node on ``--clock host``, the host on
  ``--clock simulated`` (the host sets the node's clock over the arm link before each period; every frame
  and datagram still crosses the bus and the socket).  Nothing then depends on either process's speed, so
  ``vcan-lockstep`` is *not* marked ``realtime``: it is the pair that runs on vcan0 in the kernel
  ``tools/vcan_tests.sh`` boots (UML or QEMU).  Pulling the node is the same SIGKILL (or ``kill()``) at a real time; the
  world's time it happened at is then unknown to the test, and the checks are against the last sample
  recorded: the loop finds the node silent at the next period's request (1 s of real time later) and is
  safe and stopped in that period, on the world's time.

Checked: (2) a short teleoperation empties the box with no sensor sample lost (every request
answered; late periods of a loaded machine are reported apart); (3) pulling the node after the
operator has engaged: the device renders no force within its watchdog, the loop stops (the arm cannot
be reached) within its timeouts, and the recording up to that moment opens and holds every sample the
loop recorded, the last one from before the node died.  Times are on the machine's one monotonic clock,
which both processes read.
"""

from __future__ import annotations

import math
import os
import re
import select
import signal
import subprocess
import sys
import threading
import time
import uuid
from pathlib import Path

import can
import pytest

from devices.haptic import create_key_file
from ftkit.io import load_demonstrations, save_calibration
from hil._links import multicast_works
from sim.container._armlink import arm_link_key
from sim.container._calibration import calibrate_world
from sim.container._node import WorldNode
from sim.container._remote import run_remote

ROOT = Path(__file__).resolve().parents[2]
VCAN = Path("/sys/class/net/vcan0")
READY_TIMEOUT = 180.0  # seconds; an emulated VM without KVM imports numpy and MuJoCo slowly
HOST_TIMEOUT = 600.0
BASE_ID = 0x2A
PERIOD = 0.01  # the sensor's, 100 Hz
DEVICE_WATCHDOG = 0.05
#: Per link: timeouts of a sensor request and of an arm request, the haptic rate, the allowance for a loaded
#: machine (or an emulated VM) on top of what the timeouts account for.
SETTINGS = {"virtual": {"can_timeout": 0.5, "arm_timeout": 0.5, "haptic_rate_hz": 100.0, "slack": 0.25},
            "multicast": {"can_timeout": 0.5, "arm_timeout": 0.5, "haptic_rate_hz": 100.0, "slack": 0.5},
            "vcan": {"can_timeout": 0.3, "arm_timeout": 0.5, "haptic_rate_hz": 100.0, "slack": 1.0}}
#: In lockstep: real seconds before a request counts as unanswered (only a dead node is silent; an emulated
#: VM's slowest answer is well inside them); no slack, the checks are on the world's time.
LOCKSTEP = {"can_timeout": 1.0, "arm_timeout": 1.0, "haptic_rate_hz": 100.0, "slack": 0.0}
MULTICAST_GROUP = "239.74.163.2"
KILL_AFTER_S = 0.5  # after the engagement


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    folder = tmp_path_factory.mktemp("hil-teleop")
    key = folder / "arm.key"
    create_key_file(key)
    calibration = calibrate_world(seed=1, n_poses=6, impact_duration=12.0)
    return key, calibration, save_calibration(folder / "calibration.json", calibration)


class ThreadNode:
    """The node in this process, on a virtual bus; the host runs in the caller's thread."""

    kind = "virtual"

    def __init__(self, key: Path, *, lockstep: bool = False) -> None:
        self.lockstep = lockstep
        self.settings = LOCKSTEP if lockstep else SETTINGS["virtual"]
        self.channel = f"hil-teleop-{uuid.uuid4().hex}"
        self.bus = can.Bus(interface="virtual", channel=self.channel)
        self.node = WorldNode(self.bus, arm_link_key(key), base_id=BASE_ID,
                              clock="host" if lockstep else "wall").start()
        self.killed_at = math.nan

    def host(self, key: Path, calibration, record: Path, *, kill: bool = False) -> dict:
        settings = dict(self.settings)
        settings.pop("slack")

        def on_begin(t: float) -> None:
            if kill:
                threading.Thread(target=self._kill_later, daemon=True).start()

        report = run_remote(calibration, node=self.node.server.address, key=key, can=f"virtual:{self.channel}",
                            base_id=BASE_ID, position=0, seed=0, time_limit=10.0, record=record, on_begin=on_begin,
                            clock="simulated" if self.lockstep else "wall", **settings)
        return {"success": bool(report.demonstration.labels["success"]), "lost": report.lost_samples,
                "samples": report.sensor["samples"], **report.extra}

    def _kill_later(self) -> None:
        time.sleep(KILL_AFTER_S)
        self.killed_at = time.monotonic()
        self.node.kill()

    def close(self) -> None:
        self.node.stop()
        self.bus.shutdown()


class ProcessNode:
    """``python -m sim.container node`` on vcan0 (or a multicast bus); the host is ``python -m sim.container remote``."""

    def __init__(self, key: Path, kind: str, *, lockstep: bool = False) -> None:
        self.kind = kind
        self.lockstep = lockstep
        self.settings = LOCKSTEP if lockstep else SETTINGS[kind]
        self.can = "socketcan:vcan0" if kind == "vcan" else f"udp_multicast:{MULTICAST_GROUP}"
        self.base_id = BASE_ID if kind == "vcan" else 0x10 + uuid.uuid4().int % 0x60  # others may share the group
        self.env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "sim.container", "node", "--can", self.can, "--key", str(key),
             "--base-id", hex(self.base_id), "--clock", "host" if lockstep else "wall"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=self.env,
            cwd=ROOT)
        ready, _, _ = select.select([self.proc.stdout], [], [], READY_TIMEOUT)
        line = self.proc.stdout.readline() if ready else ""
        if not line.startswith("READY"):
            self.close()
            raise AssertionError(f"the node printed no READY line within {READY_TIMEOUT:g} s: {line!r}")
        self.arm = re.search(r"arm=(\S+)", line).group(1)
        self.killed_at = math.nan

    def host(self, key: Path, calibration_file: Path, record: Path, *, kill: bool = False) -> dict:
        s = self.settings
        host = subprocess.Popen(
            [sys.executable, "-m", "sim.container", "remote", "--node", self.arm, "--key", str(key), "--can",
             self.can, "--base-id", hex(self.base_id), "--calibration", str(calibration_file), "--position", "0",
             "--seed", "0", "--time-limit", "10", "--haptic-rate", str(s["haptic_rate_hz"]), "--can-timeout",
             str(s["can_timeout"]), "--arm-timeout", str(s["arm_timeout"]), "--record", str(record),
             "--clock", "simulated" if self.lockstep else "wall"],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=self.env, cwd=ROOT)
        out = []
        deadline = time.monotonic() + HOST_TIMEOUT
        try:
            while True:
                ready, _, _ = select.select([host.stdout], [], [], max(deadline - time.monotonic(), 0))
                if not ready:
                    raise AssertionError(f"the host did not finish within {HOST_TIMEOUT:g} s: {out}")
                line = host.stdout.readline()
                if not line:
                    break
                out.append(line)
                if kill and line.startswith("engaged at"):
                    time.sleep(KILL_AFTER_S)
                    self.killed_at = time.monotonic()
                    self.proc.send_signal(signal.SIGKILL)
            err = host.communicate(timeout=60)[1]
        finally:
            if host.poll() is None:
                host.kill()
                host.communicate()
        text = "".join(out)
        assert "Traceback" not in err, err
        return {"returncode": host.returncode, "stdout": text, "stderr": err, **_parse(text)}

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.communicate(timeout=60)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.communicate()


def _parse(stdout: str) -> dict:
    """The host's summary, as the command line prints it."""
    sensor = re.search(r"^sensor: (\d+) samples, (\d+) lost", stdout, re.M)
    loop = re.search(r"^loop: (\w+) \(faults ([\w|]+)\); (\d+) late periods, (\d+) arm requests unanswered; (\d+) "
                     r"samples recorded, the last at (\S+) s; zero force rendered at (\S+) s; stopped at (\S+) s; "
                     r"world zero at (\S+) s on the clock", stdout, re.M)
    assert sensor and loop, stdout
    return {"success": "emptied after" in stdout and "not emptied" not in stdout, "samples": int(sensor.group(1)),
            "lost": int(sensor.group(2)), "state": loop.group(1), "faults": loop.group(2), "late": int(loop.group(3)),
            "arm_timeouts": int(loop.group(4)), "recorded": int(loop.group(5)),
            "last_sample_at": float(loop.group(6)), "zero_force_at": float(loop.group(7)),
            "stopped_at": float(loop.group(8)), "origin": float(loop.group(9))}


#: Why the vcan pair cannot run here, found at collection (before the module's calibration is made), or None.
_NO_VCAN = "needs vcan0 (/sys/class/net/vcan0 is missing; see tools/vcan_tests.sh)" if not VCAN.exists() else None


_VCAN_MARKS = [pytest.mark.vcan, pytest.mark.skipif(_NO_VCAN is not None, reason=str(_NO_VCAN))]


# One node per link for the module: the teleoperation (2) uses it first, then (3) pulls it (an emulated
# VM spends a minute starting each process; the host resets the world for each run).
@pytest.fixture(scope="module", params=[
    "virtual", "multicast", pytest.param("vcan", marks=[*_VCAN_MARKS, pytest.mark.realtime]),
    "virtual-lockstep", "multicast-lockstep", pytest.param("vcan-lockstep", marks=_VCAN_MARKS)])
def node(request, files):
    kind, _, lockstep = request.param.partition("-")
    if kind == "multicast":
        reason = multicast_works(MULTICAST_GROUP)
        if reason:
            pytest.skip(reason)
    n = (ThreadNode(files[0], lockstep=bool(lockstep)) if kind == "virtual"
         else ProcessNode(files[0], kind, lockstep=bool(lockstep)))
    yield n
    n.close()


def _host(node, files, record: Path, **kw) -> dict:
    key, calibration, calibration_file = files
    return node.host(key, calibration if node.kind == "virtual" else calibration_file, record, **kw)


def test_a_teleoperation_through_the_runtime_empties_the_box_with_no_sample_lost(node, files, tmp_path):
    record = tmp_path / "run.npz"
    r = _host(node, files, record)
    assert r.get("returncode", 0) == 0, r
    assert r["success"] and r["state"] == "STOPPED" and r["faults"] == "NONE", r
    assert r["lost"] == 0 and r["arm_timeouts"] == 0 and r["samples"] > 100, r  # every request answered
    (demo,) = load_demonstrations(record)
    assert demo.labels["success"] and demo.box[-1] == 1 and demo.n_samples == r["recorded"]
    assert demo.ball[-1, 2] > 0.0 and (demo.flags == 0).all()  # out through the floor; every sample valid


def test_pulling_the_node_mid_run_stops_the_loop_safely_and_keeps_the_recording(node, files, tmp_path):
    record = tmp_path / "pulled.npz"
    r = _host(node, files, record, kill=True)
    s = node.settings
    assert r.get("returncode", 1) == 1 and not r["success"], r
    assert r["state"] == "STOPPED" and ("SENSOR_SILENT" in r["faults"] or "ARM_ERROR" in r["faults"]), r
    if node.lockstep:
        # on the world's time: the next period's request finds the node silent; in that period the loop
        # renders zero force (the device has it at once) and stops (the arm cannot be reached)
        last = r["last_sample_at"]
        assert last >= 1.0, r  # engaged at 1 s, pulled later
        assert last < r["zero_force_at"] <= last + PERIOD + 1e-6, r  # times printed to the millisecond
        assert last < r["stopped_at"] <= last + PERIOD + 1e-6, r
    else:
        _check_pulled_on_the_wall_clock(node, r, s)
    # the recording up to that moment opens and is complete
    (demo,) = load_demonstrations(record)
    assert demo.n_samples == r["recorded"] > 0 and not demo.labels["success"]
    assert demo.t[-1] == pytest.approx(r["last_sample_at"], abs=1e-3)  # printed to the millisecond
    kinds = demo.events.kind.tolist()
    assert kinds[-1] == "stop" and any(k in kinds for k in ("fault.sensor_silent", "fault.arm_error")), kinds


def _check_pulled_on_the_wall_clock(node, r: dict, s: dict) -> None:
    killed = node.killed_at - r["origin"]  # the world's time of the kill
    # the safe state: no force on the operator's hand within the device's watchdog (the loop's zero, or
    # the device's own when nothing comes), the loop stopped within the timeouts of a read and two arm requests
    assert r["last_sample_at"] <= killed + PERIOD + s["slack"], (r, killed)
    assert killed - PERIOD <= r["zero_force_at"] <= killed + DEVICE_WATCHDOG + 2 * PERIOD + s["slack"], (r, killed)
    budget = PERIOD + s["can_timeout"] + 2 * s["arm_timeout"]
    assert killed < r["stopped_at"] <= killed + budget + s["slack"], (r, killed, budget)


def test_the_remote_command_reports_a_bus_that_will_not_open_in_one_line(files, capsys):
    from sim.container.__main__ import main

    key, _, calibration_file = files
    status = main(["remote", "--node", "127.0.0.1:9", "--key", str(key), "--can", "udp_multicast:192.0.2.1",
                   "--calibration", str(calibration_file)])  # not a group: CanInitializationError, not an OSError
    err = capsys.readouterr().err
    assert status == 1 and "Traceback" not in err and err.startswith("error: the CAN bus udp_multicast:192.0.2.1"), err
