"""`ros2 run` compatibility, end to end, with the real executables in separate processes.

ros2cli is not installable here, so the test resolves executables exactly as ``ros2 run``
does (ros2run.api.get_executable_path): the package prefix from the ament index under
AMENT_PREFIX_PATH, then an executable file named EXE in PREFIX/lib/PKG.  It needs the normal
(non-editable) install that ``make test`` performs into .venv.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
import uuid
import xml.etree.ElementTree as ET
from contextlib import contextmanager
from pathlib import Path

import pytest
from rclpy.node import Node
from std_msgs.msg import Float64MultiArray

from rotor_common import contract as C
from rotor_common.bag import bag_info, read_frames
from rotor_common.ros import qos_profile
from rotor_common.synthetic import synthetic_frames

from ..bags.conftest import write_sample_bag
from .helpers import spin_until

PREFIX = Path(sys.prefix)
#: Every ROS package this distribution installs.
PACKAGES = ('rotor_common', 'rub_sim_node', 'fvs_node', 'diagnosis_node', 'sensor_bridge')
#: The real executables per package.  Each issue that delivers a node adds it here.
EXECUTABLES = {'rotor_common': {'record', 'replay'}, 'rub_sim_node': {'rub_sim_node'}, 'fvs_node': {'fvs_node'}, 'sensor_bridge': {'sensor_bridge'},
               'diagnosis_node': {'diagnosis_node'}}


def ament_env() -> dict[str, str]:
    env = dict(os.environ)
    env['AMENT_PREFIX_PATH'] = str(PREFIX)
    env['PYTHONUNBUFFERED'] = '1'
    return env


def resolve(package: str, executable: str) -> Path:
    """PREFIX/lib/PKG/EXE, found the way `ros2 run PKG EXE` finds it."""
    from ament_index_python.packages import PackageNotFoundError, get_package_prefix

    old = os.environ.get('AMENT_PREFIX_PATH')
    os.environ['AMENT_PREFIX_PATH'] = str(PREFIX)
    try:
        prefix = Path(get_package_prefix(package))
    except PackageNotFoundError:
        pytest.fail(f'package {package} not in the ament index under {PREFIX}; run `make install`')
    finally:
        if old is None:
            os.environ.pop('AMENT_PREFIX_PATH')
        else:
            os.environ['AMENT_PREFIX_PATH'] = old
    libdir = prefix / 'lib' / package
    found = [p for p in libdir.iterdir() if p.name == executable and p.is_file() and os.access(p, os.X_OK)] if libdir.is_dir() else []
    if not found:
        pytest.fail(f'No executable found: {package} {executable} (looked in {libdir})')
    return found[0]


def test_every_package_is_in_the_ament_index():
    """All five packages resolve under the venv prefix, with their package.xml in share/."""
    for package in PACKAGES:
        marker = PREFIX / 'share' / 'ament_index' / 'resource_index' / 'packages' / package
        assert marker.is_file(), f'missing ament marker {marker}: run `make install` (not pip install -e)'
        xml = PREFIX / 'share' / package / 'package.xml'
        assert ET.parse(xml).getroot().findtext('name') == package


def test_lib_dirs_hold_exactly_the_real_executables():
    """Only delivered nodes have executables: no placeholders."""
    for package in PACKAGES:
        libdir = PREFIX / 'lib' / package
        have = {p.name for p in libdir.iterdir() if os.access(p, os.X_OK)} if libdir.is_dir() else set()
        assert have == EXECUTABLES.get(package, set()), package
        for exe in have:
            assert resolve(package, exe).is_file()


def _node_up(executor, probe: Node, name: str, timeout: float = 20.0) -> None:
    spin_until(executor, lambda: name in probe.get_node_names(), timeout=timeout, what=f'node {name} in the graph')


def _start(cmd: list[str]) -> subprocess.Popen:
    return subprocess.Popen(cmd, env=ament_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


@contextmanager
def _processes(*cmds: list[str]):
    """Start executables; on leaving, SIGINT them and collect ``(returncodes, outputs)`` into the
    yielded dict (killed if they do not stop)."""
    procs = [_start(c) for c in cmds]
    result: dict = {}
    try:
        yield result
        for p in procs:
            p.send_signal(signal.SIGINT)
        result['outputs'] = [p.communicate(timeout=20)[0] for p in procs]
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
        result['codes'] = [p.poll() for p in procs]


def _collect(context, executor, namespace, spec, decode) -> tuple[Node, list]:
    """A probe node in ``namespace`` that appends decoded messages of ``spec``: (node, list)."""
    got: list = []
    probe = Node('probe', namespace=namespace, context=context)
    executor.add_node(probe)
    probe.create_subscription(Float64MultiArray, spec.name, lambda m: got.append(decode(m)), qos_profile(spec.qos))
    return probe, got


def _publish_frames(executor, pub, count: int, period: float = 0.0) -> int:
    for header, samples in synthetic_frames(count):
        pub.publish(C.encode_frame(header, samples))
        executor.spin_once(timeout_sec=period or 0.001)
    return count


@pytest.mark.parametrize('how', ['ros2 run', 'console script'])
@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM])
def test_recorder_comes_up_and_finalises_the_bag_on_signal(context, executor, namespace, tmp_path, how, sig):
    """`ros2 run rotor_common record --ros-args ...` (and `rubmon_record --ros-args ...`) comes up,
    records, and on SIGINT or SIGTERM closes a bag that reads without reindexing."""
    exe = str(resolve('rotor_common', 'record')) if how == 'ros2 run' else str(PREFIX / 'bin' / 'rubmon_record')
    name = f'rec_{uuid.uuid4().hex[:8]}'
    bag = tmp_path / 'bag'
    proc = _start([exe, '--ros-args', '-r', f'__node:={name}', '-p', f'output:={bag}', '-p', f'regex:=^{namespace}/',
                   '-p', 'discovery_period:=0.05'])
    try:
        probe = Node('probe', namespace=namespace, context=context)
        executor.add_node(probe)
        pub = probe.create_publisher(Float64MultiArray, C.SHAFT_DISPLACEMENT.name, qos_profile(C.FRAME_QOS))
        _node_up(executor, probe, name)
        spin_until(executor, lambda: pub.get_subscription_count() == 1, what='recorder subscribed')
        _publish_frames(executor, pub, 30)
        assert pub.wait_for_all_acked()
        proc.send_signal(sig)
        out, _ = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, out
    assert 'closed: 30 messages' in out
    info = bag_info(bag)
    assert {t.name: t.count for t in info.topics} == {f'{namespace}/shaft/displacement': 30}


def test_recorder_kill9_loses_at_most_about_one_second(context, executor, namespace, tmp_path):
    """Frames at 50/s for about 3 s, then `kill -9` on the recorder: after `rubmon bag reindex`,
    the bag holds a gap-free prefix of the frames missing at most 1 s (50 frames)."""
    bag = tmp_path / 'bag'
    name = f'rec_{uuid.uuid4().hex[:8]}'
    proc = _start([str(resolve('rotor_common', 'record')), '--ros-args', '-r', f'__node:={name}', '-p', f'output:={bag}',
                   '-p', f'regex:=^{namespace}/', '-p', 'discovery_period:=0.05'])
    try:
        probe = Node('probe', namespace=namespace, context=context)
        executor.add_node(probe)
        pub = probe.create_publisher(Float64MultiArray, C.SHAFT_DISPLACEMENT.name, qos_profile(C.FRAME_QOS))
        spin_until(executor, lambda: pub.get_subscription_count() == 1, timeout=20, what='recorder subscribed')
        sent = 0
        t_end = time.monotonic() + 3.0
        for header, samples in synthetic_frames(1000):
            pub.publish(C.encode_frame(header, samples))
            sent += 1
            executor.spin_once(timeout_sec=0.02)
            if time.monotonic() > t_end:
                break
        assert pub.wait_for_all_acked()  # the recorder has every frame in memory or on disk
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == -signal.SIGKILL
    rubmon = PREFIX / 'bin' / 'rubmon'
    fix = subprocess.run([str(rubmon), 'bag', 'reindex', str(bag)], capture_output=True, text=True, check=False)
    assert fix.returncode == 0, fix.stderr
    seqs = [v.header.seq for _, _, v in read_frames(bag)]
    assert seqs == list(range(len(seqs)))
    assert len(seqs) >= sent - 50, f'sent {sent}, recovered {len(seqs)}'


def test_replay_executable_delivers_a_bag(context, executor, tmp_path):
    """`ros2 run rotor_common replay --ros-args -p bag:=... -p afap:=true` republishes every frame."""
    bag = write_sample_bag(tmp_path / 'b', frames=50)
    probe = Node('probe', context=context)
    executor.add_node(probe)
    got: list[int] = []
    probe.create_subscription(Float64MultiArray, '/shaft/displacement', lambda m: got.append(C.decode_frame(m).header.seq), qos_profile(C.FRAME_QOS))
    proc = _start([str(resolve('rotor_common', 'replay')), '--ros-args', '-p', f'bag:={bag}', '-p', 'afap:=true',
                   '-p', 'wait_for_subscribers:=1', '-p', 'topics:=[/shaft/displacement]'])
    try:
        spin_until(executor, lambda: len(got) == 50, timeout=30, what='50 frames')
        out, _ = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, out
    assert got == list(range(50))
    assert 'all acknowledged' in out


def test_bad_parameter_exits_2_with_one_line(tmp_path):
    """`ros2 run rotor_common replay` with a missing bag: exit 2, one line, no traceback."""
    proc = subprocess.run([str(resolve('rotor_common', 'replay')), '--ros-args', '-p', f'bag:={tmp_path}/nope'],
                          env=ament_env(), capture_output=True, text=True, timeout=30, check=False)
    assert proc.returncode == 2
    assert proc.stderr.strip().count('\n') == 0 and 'no such bag directory' in proc.stderr
    assert 'Traceback' not in proc.stderr + proc.stdout


@pytest.mark.parametrize('how', ['ros2 run', 'console script'])
def test_rub_sim_node_comes_up_and_publishes(context, executor, namespace, how):
    """`ros2 run rub_sim_node rub_sim_node --ros-args ...` (and `rub_sim_node --ros-args ...`) comes
    up in a namespace, publishes contract frames, and exits 0 on SIGINT."""
    exe = str(resolve('rub_sim_node', 'rub_sim_node')) if how == 'ros2 run' else str(PREFIX / 'bin' / 'rub_sim_node')
    name = f'sim_{uuid.uuid4().hex[:8]}'
    with _processes([exe, '--ros-args', '-r', f'__node:={name}', '-r', f'__ns:={namespace}', '-p', 'rpm:=1800.0',
                     '-p', 'pacing:=afap']) as run:
        probe, got = _collect(context, executor, namespace, C.SHAFT_DISPLACEMENT, C.decode_frame)
        _node_up(executor, probe, name, timeout=60)
        spin_until(executor, lambda: len(got) >= 5, timeout=60, what='5 frames')
    assert run['codes'] == [0], run.get('outputs')
    assert got[0].header.speed == pytest.approx(1800 * 2 * 3.141592653589793 / 60)


def test_sim_to_fvs_across_processes(context, executor, namespace):
    """`ros2 run rub_sim_node rub_sim_node` and `ros2 run fvs_node fvs_node` as two processes in one
    namespace: fvs/shaft spectra arrive, referenced to the simulator's frames, 1X forward at 1500 rpm."""
    with _processes([str(resolve('rub_sim_node', 'rub_sim_node')), '--ros-args', '-r', f'__ns:={namespace}', '-p', 'rpm:=1500.0'],
                    [str(resolve('fvs_node', 'fvs_node')), '--ros-args', '-r', f'__ns:={namespace}']) as run:
        _, got = _collect(context, executor, namespace, C.FVS_SHAFT, C.decode_spectrum)
        spin_until(executor, lambda: len(got) >= 3, timeout=60, what='3 spectra')
    assert run['codes'] == [0, 0], run.get('outputs')
    sp = got[-1]
    i = list(sp.column('order')).index(1.0)
    assert sp.column('Rb')[i] > 0 and sp.header.source_seq >= 0
    assert sp.header.flags & C.Flags.SIMULATED


def test_sensor_bridge_plays_a_file_across_processes(context, executor, namespace, tmp_path):
    """`ros2 run sensor_bridge sensor_bridge --ros-args -p file:=run.npz` publishes the recording."""
    from rotor_common.cli import main as rubmon

    assert rubmon(['simulate', '--rpm', '1500', '--duration', '1', '--settle', '0.1', '--out', str(tmp_path / 'r.npz')]) == 0
    with _processes([str(resolve('sensor_bridge', 'sensor_bridge')), '--ros-args', '-r', f'__ns:={namespace}',
                     '-p', f'file:={tmp_path / "r.npz"}', '-p', 'loop:=true']) as run:
        _, got = _collect(context, executor, namespace, C.SHAFT_DISPLACEMENT, C.decode_frame)
        spin_until(executor, lambda: len(got) >= 3, timeout=60, what='3 frames')
    assert run['codes'] == [0], run.get('outputs')
    assert got[1].header.sample_index - got[0].header.sample_index == 1024


def test_sim_fvs_diagnosis_across_processes(context, executor, namespace):
    """`ros2 run` of rub_sim_node (1800 rpm, the model's clearance: intermittent rub), fvs_node and
    diagnosis_node as three processes: rub/severity reports a rub, and the rub status on
    /diagnostics carries this namespace's hardware_id."""
    from diagnostic_msgs.msg import DiagnosticArray
    from std_msgs.msg import UInt8

    hwid = f'rig{namespace}'
    with _processes([str(resolve('rub_sim_node', 'rub_sim_node')), '--ros-args', '-r', f'__ns:={namespace}', '-p', 'rpm:=1800.0'],
                    [str(resolve('fvs_node', 'fvs_node')), '--ros-args', '-r', f'__ns:={namespace}'],
                    [str(resolve('diagnosis_node', 'diagnosis_node')), '--ros-args', '-r', f'__ns:={namespace}',
                     '-p', f'hardware_id:={hwid}']) as run:
        probe = Node('probe', namespace=namespace, context=context)
        executor.add_node(probe)
        sev: list[int] = []
        rub: list = []
        probe.create_subscription(UInt8, C.RUB_SEVERITY.name, lambda m: sev.append(m.data), qos_profile(C.RUB_SEVERITY.qos))
        probe.create_subscription(DiagnosticArray, '/diagnostics',
                                  lambda m: rub.extend(s for s in m.status if s.hardware_id == hwid and s.name == 'diagnosis_node: rub'), 10)
        spin_until(executor, lambda: sev and max(sev) >= 1, timeout=90, what='a rub on rub/severity')
        spin_until(executor, lambda: any(s.level[0] in (1, 2) and 'rub' in s.message for s in rub), timeout=20, what='rub status')
    assert run['codes'] == [0, 0, 0], run.get('outputs')
