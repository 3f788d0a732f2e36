"""Two hosts, emulated: ``sim_node`` and ``wbc_node`` in two network namespaces joined by a veth
pair, ``ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET`` inside them only, close the loop in lockstep.

The namespaces have nothing but their loopback and their end of the veth pair (addresses in
10.231.0.0/16 assigned here), so no DDS traffic can leave them; they are deleted afterwards.  A
recorder beside the sim takes ``/odom`` and ``/wbc/effort_command``; the veth counters show that
the commands crossed the pair.  Skipped, with the reason, where network namespaces cannot be
made (not root, no ``ip``, a kernel or container that refuses them).
"""

from __future__ import annotations

import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from wip_msgs_py.bag.reader import BagReader
from wip_msgs_py.paths import config_path

from wip_msgs_py import names

pytestmark = [pytest.mark.dds, pytest.mark.slow]

END_TIME_S = 2.0


def _ip(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(["ip", *args], capture_output=True, text=True, timeout=30)


def _netns_unavailable() -> str:
    """Why network namespaces cannot be made here ('' when they can)."""
    if shutil.which("ip") is None:
        return "no 'ip' command (iproute2)"
    if os.geteuid() != 0:
        return "not root: 'ip netns add' needs CAP_SYS_ADMIN"
    probe = f"wipprobe{os.getpid()}"
    out = _ip("netns", "add", probe)
    if out.returncode != 0:
        return f"'ip netns add' failed: {out.stderr.strip()}"
    _ip("netns", "del", probe)
    return ""


class TwoHosts:
    """Network namespaces ``a`` and ``b``, each with lo and one end of a veth pair."""

    def __init__(self) -> None:
        tag = os.getpid() % 100_000
        self.ns = {"a": f"wiph{tag}a", "b": f"wiph{tag}b"}
        self.dev = {"a": f"wh{tag}a", "b": f"wh{tag}b"}
        subnet = f"10.231.{tag % 250}"
        self.addr = {"a": f"{subnet}.1", "b": f"{subnet}.2"}

    def __enter__(self) -> TwoHosts:
        try:
            for side in "ab":
                self._check(_ip("netns", "add", self.ns[side]))
            self._check(_ip("link", "add", self.dev["a"], "type", "veth", "peer", self.dev["b"]))
            for side in "ab":
                ns, dev = self.ns[side], self.dev[side]
                self._check(_ip("link", "set", dev, "netns", ns))
                self._check(_ip("-n", ns, "addr", "add", f"{self.addr[side]}/24", "dev", dev))
                self._check(_ip("-n", ns, "link", "set", "lo", "up"))
                self._check(_ip("-n", ns, "link", "set", dev, "up"))
        except BaseException:
            self.__exit__(None, None, None)
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        for ns in self.ns.values():  # deleting a namespace deletes its end of the pair
            _ip("netns", "del", ns)

    @staticmethod
    def _check(out: subprocess.CompletedProcess) -> None:
        if out.returncode != 0:
            raise RuntimeError(f"{' '.join(out.args)}: {out.stderr.strip()}")

    def run(self, side: str, argv: list[str], log: Path, env: dict[str, str]) -> subprocess.Popen:
        """Start ``argv`` inside namespace ``side`` with ``env`` (SUBNET discovery)."""
        with open(log, "w") as fh:
            return subprocess.Popen(
                ["ip", "netns", "exec", self.ns[side], *argv],
                stdout=fh,
                stderr=subprocess.STDOUT,
                env=env,
            )

    def veth_bytes(self, side: str) -> tuple[int, int]:
        """(rx, tx) bytes of ``side``'s end of the pair."""
        out = _ip("-s", "-j", "-n", self.ns[side], "link", "show", "dev", self.dev[side])
        self._check(out)
        stats = json.loads(out.stdout)[0]["stats64"]
        return int(stats["rx"]["bytes"]), int(stats["tx"]["bytes"])


def _params(file: str) -> list[str]:
    return ["--params-file", str(config_path(file))]


def _wait_for(text: str, log: Path, procs: list[subprocess.Popen], timeout_s: float = 180.0):
    """Wait until ``log`` holds ``text``; fail, with every log, if a process exits first."""
    deadline = time.monotonic() + timeout_s
    while text not in log.read_text():
        dead = [p.args for p in procs if p.poll() is not None]
        assert not dead and time.monotonic() < deadline, (
            f"no {text!r} in {log.name}; exited {dead}:\n"
            + "\n".join(f"{f.name}:\n{f.read_text()}" for f in sorted(log.parent.glob("*.log")))
        )
        time.sleep(0.1)


def _pitch(q) -> float:
    return math.asin(max(-1.0, min(1.0, 2.0 * (q.w * q.y - q.z * q.x))))


@pytest.mark.parametrize("discovery", ["multicast", "static_peers"])
def test_sim_and_wbc_on_two_hosts_close_the_loop_upright(tmp_path, discovery):
    """``multicast``: SUBNET discovery as on a LAN; ``static_peers``: the same with
    ``ROS_STATIC_PEERS`` naming the other host (the recipe for networks without multicast)."""
    reason = _netns_unavailable()
    if reason:
        pytest.skip(reason)
    py = [sys.executable, "-m"]
    base_env = {
        **os.environ,
        "ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET",
        "OMP_NUM_THREADS": "1",
        "OPENBLAS_NUM_THREADS": "1",
    }
    procs: list[subprocess.Popen] = []
    bag = tmp_path / "bag"
    logs = {role: tmp_path / f"{role}.log" for role in ("recorder", "wbc", "sim")}
    with TwoHosts() as hosts:
        env = {side: dict(base_env) for side in "ab"}
        if discovery == "static_peers":
            env["a"]["ROS_STATIC_PEERS"] = hosts.addr["b"]
            env["b"]["ROS_STATIC_PEERS"] = hosts.addr["a"]
        try:
            recorder = [*py, "wip_msgs_py.bag", "record", "--all", "-o", str(bag)]
            procs.append(hosts.run("a", recorder, logs["recorder"], env["a"]))
            wbc = [*py, "wip_wbc.wbc_node", "--ros-args", *_params("wbc.yaml")]
            procs.append(hosts.run("b", [*wbc, "-p", "use_sim_time:=true"], logs["wbc"], env["b"]))
            # host a's recorder subscribes the command once it discovered host b's wbc
            effort = names.resolve_topic(names.EFFORT_COMMAND)
            _wait_for(f"recording {effort} ", logs["recorder"], procs)
            sim = [
                *(*py, "wip_sim_bridge.sim.sim_node", "--ros-args", *_params("sim.yaml")),
                *("-p", f"end_time:={END_TIME_S}"),
                *("-p", f"wait_for_nodes:=[{names.RECORDER_NODE}]"),
            ]
            procs.append(hosts.run("a", sim, logs["sim"], env["a"]))
            _wait_for("end_time", logs["sim"], procs)
            time.sleep(1.0)  # the final state, re-published, reaches the recorder
            rx_a, tx_a = hosts.veth_bytes("a")
        finally:
            for p in procs:
                if p.poll() is None:
                    p.send_signal(signal.SIGINT)
            for p in procs:
                try:
                    p.wait(timeout=20)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait()
    assert [p.returncode for p in procs] == [0, 0, 0], [p.args for p in procs]
    odom = [msg for _, msg in BagReader(bag).decoded([names.resolve_topic(names.ODOM)])]
    efforts = list(BagReader(bag).decoded([effort]))
    stamps = sorted({m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in odom})
    assert stamps[-1] == round(END_TIME_S * 1e9), stamps[-5:]
    pitch = [_pitch(m.pose.pose.orientation) for m in odom]
    final = odom[-1].pose.pose.position
    effort_bytes = sum(len(m.data) for m, _ in efforts)
    print(
        f"{discovery}: {len(efforts)} effort commands ({effort_bytes} B of CDR) over the veth "
        f"(host a rx {rx_a} B, tx {tx_a} B); final x {final.x:.6f} m, y {final.y:.6f} m, "
        f"final pitch {pitch[-1]:.5f} rad, pitch range [{min(pitch):.5f}, {max(pitch):.5f}] rad"
    )
    # every state 0 .. 2 s answered by the wbc on the other host, across the veth pair (the
    # final state, re-published after end_time, gets its answer again: counted once)
    answered = {c.header.stamp.sec * 10**9 + c.header.stamp.nanosec for _, c in efforts}
    assert len(answered) == round(END_TIME_S / 0.01) + 1
    assert rx_a > effort_bytes
    # upright: the base pitch stays at its balanced start (about -0.25 rad for Krang)
    assert max(pitch) - min(pitch) < 0.05 and max(abs(p) for p in pitch) < 0.5
    assert math.hypot(final.x, final.y) < 0.05
