"""Two hosts on one machine: the controller side (pendulumd, the recorder) in the caller's network
namespace and the plant side (pendulum-sim) in a second one, joined by a veth pair, LCM with
ttl=1 on a multicast route over the veth, as it runs between two real machines.

The caller must already be in a network namespace of its own (tools/demo runs under
`unshare --net`, the tests call `enter_private_netns()`): the veth, its addresses and its routes
exist only inside the two namespaces and vanish with them. `PlantHost` refuses to run in a
namespace that has any interface but loopback (the machine's own, or one already set up).
"""
import json
import os
import subprocess


import pendulum_hil as hil

# ttl=1: the datagrams cross the link and no further. The receive buffer as on loopback.
LCM_URL = "udpm://239.255.76.67:7667?ttl=1&recv_buf_size=8388608"
# A /30 of the private range, on the veth only: the controller .1, the plant .2.
CONTROLLER_ADDR = "10.167.76.1"
PLANT_ADDR = "10.167.76.2"
PREFIX = 30
CONTROLLER_IF = "pdl-ctl"
PLANT_IF = "pdl-plant"
# The drive's CAN bus between the two sides (--drive can): a vxcan pair, the bridge's end on the
# controller side, the drive's (the simulator's emulator) on the plant side, as a CAN cable
# between the two machines would be.
CONTROLLER_CAN = "vxcan-ctl"
PLANT_CAN = "vxcan-plant"


def _netns_id(pid="self"):
    return os.stat(f"/proc/{pid}/ns/net").st_ino


def _ip(*args, ns_pid=None):
    cmd = ["ip", *args]
    if ns_pid is not None:
        cmd = ["nsenter", f"--net=/proc/{ns_pid}/ns/net", "--"] + cmd
    subprocess.run(cmd, check=True)


class PlantHost:
    """The plant side's network namespace, held by a sleeping child of ours, and the veth pair to
    it. `wrap(args)` runs a command there. Use as a context manager."""

    def __init__(self):
        links = [l["ifname"] for l in json.loads(subprocess.run(
            ["ip", "-j", "link", "show"], capture_output=True, text=True, check=True).stdout)]
        if links != ["lo"]:
            # A fresh namespace has loopback alone; anything else may be the machine's own.
            raise RuntimeError("two hosts: run inside a fresh network namespace of your own "
                               f"(unshare --net), not in one with {links}")
        self.holder = subprocess.Popen(["unshare", "--net", "--", "sleep", "infinity"])
        try:
            self._wait_for_namespace()
            self._link()
        except BaseException:
            self.close()
            raise

    @property
    def pid(self):
        return self.holder.pid

    def _wait_for_namespace(self):
        # unshare execs sleep once the namespace exists: until then the PID is in ours.
        for _ in range(200):
            if _netns_id(self.pid) != _netns_id():
                return
            if self.holder.poll() is not None:
                raise RuntimeError("unshare --net failed")
            subprocess.run(["sleep", "0.01"])
        raise RuntimeError("the plant namespace did not appear")

    def _link(self):
        _ip("link", "add", CONTROLLER_IF, "type", "veth", "peer", "name", PLANT_IF,
            "netns", str(self.pid))
        for ns, dev, addr in ((None, CONTROLLER_IF, CONTROLLER_ADDR),
                              (self.pid, PLANT_IF, PLANT_ADDR)):
            _ip("link", "set", "lo", "up", ns_pid=ns)
            _ip("addr", "add", f"{addr}/{PREFIX}", "dev", dev, ns_pid=ns)
            _ip("link", "set", dev, "multicast", "on", "up", ns_pid=ns)
            # The route gives the datagrams their interface and their source address; it
            # replaces a loopback route for the same range.
            _ip("route", "replace", "239.0.0.0/8", "dev", dev, "src", addr, ns_pid=ns)

    def add_can_link(self):
        """The vxcan pair CONTROLLER_CAN (here) / PLANT_CAN (the plant side), both up. Needs the
        vxcan module (tools/guest run --vxcan loads it in the guest)."""
        _ip("link", "add", CONTROLLER_CAN, "type", "vxcan", "peer", "name", PLANT_CAN,
            "netns", str(self.pid))
        _ip("link", "set", CONTROLLER_CAN, "up")
        _ip("link", "set", PLANT_CAN, "up", ns_pid=self.pid)

    def wrap(self, args):
        return ["nsenter", f"--net=/proc/{self.pid}/ns/net", "--"] + [str(a) for a in args]

    def close(self):
        """Removes the veth and the vxcan pair (both ends each) and the plant's namespace, and
        routes multicast on loopback again, as for one host."""
        subprocess.run(["ip", "link", "del", CONTROLLER_IF], stderr=subprocess.DEVNULL)
        subprocess.run(["ip", "link", "del", CONTROLLER_CAN], stderr=subprocess.DEVNULL)
        if self.holder.poll() is None:
            self.holder.kill()
        self.holder.wait()
        subprocess.run(["ip", "route", "replace", "239.0.0.0/8", "dev", "lo", "src", "127.0.0.1"],
                       check=True)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class TwoHostRun(hil.HilRun):
    """A HilRun with the simulator on the plant side of `plant` (a PlantHost) and LCM with
    ttl=1 on both sides."""

    def __init__(self, build_dir, log_dir, plant, **kw):
        super().__init__(build_dir, log_dir, **kw)
        self.plant = plant
        self.env["LCM_DEFAULT_URL"] = LCM_URL
        # The recorder listens on the controller side, with the run's URL.
        log_path = kw.get("log_path")
        self.rec.close()
        self.lc.close()
        self.lc = hil.Bus(LCM_URL)
        self.rec = hil.Recorder(self.lc, log_path)

    def sim_args(self, extra=()):
        return self.plant.wrap(super().sim_args(extra))
