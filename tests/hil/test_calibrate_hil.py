"""``ftkit-calibrate --can`` against a sensor node on a link, written once and run on four links.

- ``virtual`` (the default run): the node replays the impact test in its own thread, the command
  line records it in the test's thread, on the wall clock, over python-can's virtual bus;
- ``vcan`` (marked ``vcan`` and ``realtime``, run where vcan0 is the host's own): the node is its own
  process (``python -m devices.ftcan.emulator --interface socketcan --channel vcan0 --replay ...``), the
  command line another (``python -m ftkit.cli.calibrate --can socketcan:vcan0 ...``), both on the wall
  clock;
- ``vcan-lockstep`` (marked ``vcan``: it runs in the kernel ``tools/vcan_tests.sh`` boots) and
  ``multicast-lockstep`` (the default run, python-can's ``udp_multicast`` bus between the two processes):
  the same two processes in lockstep.  The node's replay moves 1 / rate per gauge request
  (``--time-per-request``) and the command line's ``main`` runs on a :class:`ftkit.clock.SimulatedClock`
  in its own process, so that each of its ticks is one request, stamped at the tick's time.  Every
  frame crosses the bus; what a slow VM changes is only how long the run takes.

The impact test is eight seconds of the container world's MuJoCo recording bundled with ftkit
(two blows); the truth is the model's fundamental, from its linearisation, in
``ftkit/data/impact_default.csv.meta.json``.  The node starts the replay at the host's first
gauge request, so the host records the same eight seconds however long it took to start.
"""

from __future__ import annotations

import json
import os
import re
import select
import signal
import subprocess
import sys
import uuid
from pathlib import Path

import can
import numpy as np
import pytest

from devices.ftcan import SensorEmulator
from devices.ftcan.emulator import _FromFirstRead, make_source
from ftkit.cli.calibrate import main
from ftkit.io import load_filter, read_recording
from hil._links import multicast_works

ROOT = Path(__file__).resolve().parents[2]
VCAN = Path("/sys/class/net/vcan0")
DATA = ROOT / "ftkit" / "data"
META = json.loads((DATA / "impact_default.csv.meta.json").read_text())
READY_TIMEOUT = 180.0  # seconds; an emulated VM without KVM imports numpy slowly
HOST_TIMEOUT = 900.0  # the whole host run in such a VM: start, 8 s of recording, identification
DURATION = 8.0
SLICE = (2.5, 2.5 + DURATION)  # the bundled recording's blows at 3.4 and 8.3 s, with their ringing
BASE_ID = 0x3F
MULTICAST_GROUP = "239.74.163.3"  # not the teleoperation tests' group
#: The host in lockstep: the command line's main on a simulated clock, in a process of its own.
LOCKSTEP_HOST = ("import sys; from ftkit.cli.calibrate import main; from ftkit.clock import SimulatedClock; "
                 "sys.exit(main(sys.argv[1:], clock=SimulatedClock()))")


@pytest.fixture(scope="module")
def impact_csv(tmp_path_factory):
    rows = np.loadtxt(DATA / "impact_default.csv", delimiter=",", skiprows=1)
    part = rows[(rows[:, 0] >= SLICE[0] - 1e-9) & (rows[:, 0] < SLICE[1] - 1e-9)]
    path = tmp_path_factory.mktemp("hil-calibrate") / "impact.csv"
    np.savetxt(path, part, fmt="%.9g", delimiter=",", header="t,fx,fy,fz,tx,ty,tz", comments="")
    return path


def _fundamental(stdout: str) -> float:
    match = re.search(r"^fundamental +([0-9.]+) \+/- ", stdout, re.M)
    assert match, stdout
    return float(match.group(1))


def _in_threads(impact_csv: Path, tmp_path: Path, capsys) -> tuple[int, str, str, float]:
    channel = f"hil-calibrate-{uuid.uuid4().hex}"
    bus = can.Bus(interface="virtual", channel=channel)
    source = _FromFirstRead(make_source(recording=str(impact_csv)))
    node = SensorEmulator(bus, source, base_id=BASE_ID, seed=0)
    source.arm()
    rate = 100.0
    try:
        with node:
            code = main(["--can", f"virtual:{channel}", "--base-id", hex(BASE_ID), "--duration", str(DURATION),
                         "--rate", str(rate), "--save-recording", str(tmp_path / "rec.csv"),
                         "--out", str(tmp_path / "filter.json")])
    finally:
        bus.shutdown()
    captured = capsys.readouterr()
    return code, captured.out, captured.err, rate


def _in_processes(impact_csv: Path, tmp_path: Path, link: str) -> tuple[int, str, str, float]:
    kind, _, lockstep = link.partition("-")
    interface, channel = ("socketcan", "vcan0") if kind == "vcan" else ("udp_multicast", MULTICAST_GROUP)
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    if lockstep:  # the paper's rate: the run's length, not its outcome, depends on the VM's speed
        rate, timeout = 100.0, "10"
        start = ["--time-per-request", str(1.0 / rate)]
        host_cmd = [sys.executable, "-c", LOCKSTEP_HOST]
    else:
        rate, timeout = 50.0, "2"  # gentle on a loaded host; the 7.5 Hz fundamental needs far less
        start = ["--replay-start", "first-read"]
        host_cmd = [sys.executable, "-m", "ftkit.cli.calibrate"]
    node = subprocess.Popen(
        [sys.executable, "-m", "devices.ftcan.emulator", "--interface", interface, "--channel", channel,
         "--replay", str(impact_csv), *start, "--base-id", hex(BASE_ID), "--seed", "0"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=ROOT,
    )
    try:
        ready, _, _ = select.select([node.stdout], [], [], READY_TIMEOUT)
        assert ready, f"emulator printed no READY line within {READY_TIMEOUT:g} s"
        line = node.stdout.readline()
        assert line.startswith("READY"), (line, node.stderr.read() if node.poll() is not None else "")
        host = subprocess.run(
            [*host_cmd, "--can", f"{interface}:{channel}", "--base-id", hex(BASE_ID),
             "--duration", str(DURATION), "--rate", str(rate), "--timeout", timeout,
             "--save-recording", str(tmp_path / "rec.csv"), "--out", str(tmp_path / "filter.json")],
            capture_output=True, text=True, env=env, cwd=ROOT, timeout=HOST_TIMEOUT, check=False,
        )
    finally:
        node.send_signal(signal.SIGTERM)
        try:
            node.communicate(timeout=60)
        except subprocess.TimeoutExpired:
            node.kill()
            node.communicate()
    assert node.returncode == 0, f"the emulator exited with {node.returncode}"
    return host.returncode, host.stdout, host.stderr, rate


# The vcan run records live on the wall clock (50 Hz) and is marked realtime: in the kernels
# tools/vcan_tests.sh boots it does not keep time (in QEMU's software emulation the node's timing jitter
# moved the fundamental found by 1 %, 7.571 Hz against 7.496, on an otherwise idle host; in User-Mode
# Linux a 67 ms gap lost a sample), so it runs where vcan0 is the host's own.  Its lockstep twin runs there.
@pytest.fixture(params=[
    "virtual", "multicast-lockstep",
    pytest.param("vcan", marks=[pytest.mark.vcan, pytest.mark.realtime]),
    pytest.param("vcan-lockstep", marks=pytest.mark.vcan),
])
def link(request):
    if request.param.startswith("vcan") and not VCAN.exists():
        pytest.skip("needs vcan0 (/sys/class/net/vcan0 is missing; see tools/vcan_tests.sh)")
    if request.param.startswith("multicast"):
        reason = multicast_works(MULTICAST_GROUP)
        if reason is not None:
            pytest.skip(reason)
    return request.param


def test_ftkit_calibrate_finds_the_models_fundamental_over_the_link(link, impact_csv, tmp_path, capsys):
    if link == "virtual":
        code, stdout, stderr, rate = _in_threads(impact_csv, tmp_path, capsys)
    else:
        code, stdout, stderr, rate = _in_processes(impact_csv, tmp_path, link)
    assert code == 0, stderr
    assert "Traceback" not in stderr
    truth = META["fundamental_hz"]
    assert _fundamental(stdout) == pytest.approx(truth, rel=0.005)
    assert load_filter(tmp_path / "filter.json").fundamental_hz == pytest.approx(truth, rel=0.005)
    # the two blows replayed, each seen (whether the second counts as a blow or as a knock of the
    # ball depends on the ringing it adds over the first's, which the sampling's jitter moves)
    impacts = re.search(r"^impacts +(\d+) blow\(s\) and (\d+) secondary", stdout, re.M)
    assert impacts and int(impacts.group(1)) >= 1 and int(impacts.group(1)) + int(impacts.group(2)) >= 2, stdout
    saved = read_recording(tmp_path / "rec.csv")  # saved first, the file the identification read back
    assert saved.fs == rate and saved.duration == pytest.approx(DURATION, abs=3.0 / rate)  # an emulated VM ends late
    assert stdout.splitlines()[1] == f"wrote        recording {tmp_path / 'rec.csv'}"
    if link.endswith("-lockstep"):  # every tick one request, answered, at the tick's time
        assert re.search(r"^recorded .*: (\d+) samples at .*; 0 lost, 0 late, 0 saturated", stdout, re.M), stdout
        # the k-th sample is the replay at k / rate, to the gauges' resolution (one tick off: 5.6 N)
        replay = make_source(recording=str(impact_csv))
        truth = np.array([replay(k / rate) for k in range(saved.t.size)])
        error = np.abs(saved.wrench - truth).max(axis=0)
        assert np.all(error[:3] < 0.25) and np.all(error[3:] < 0.005), error

