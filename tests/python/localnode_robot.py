"""The CMo-R's nodes as python-canopen LocalNode slaves, built from EDS files: four drives, four
force sensors and a pose source, with a kinematic robot behind them. A third-party CANopen
stack on the device side, for the project's controller to configure and drive.

The drives are as their EDS says at power-on (the vendor-rpm one: event-driven PDOs, TPDO1 the
statusword alone): they use the PDO configuration the master writes by SDO when NMT starts them,
run a CiA 402 state machine on the controlword, apply the target velocity (in the EDS's drive
units) at SYNC, and send their synchronous TPDOs. python-canopen's LocalNode keeps what SDO
writes and answers uploads from it; NMT reset is completed here with the boot-up it omits.

Runs until DURATION_S has passed; prints one JSON line: whether the robot moved around the
circle, its largest radial error once tracking, and what the controller configured.

usage: localnode_robot.py BUS DRIVE_EDS FORCE_EDS POSE_EDS DURATION_S
"""

import json
import math
import sys
import threading
import time

import canopen

bus, drive_eds, force_eds, pose_eds, duration_s = sys.argv[1:6]
duration_s = float(duration_s)
DRIVES = [1, 2, 3, 4]            # front-left, front-right, rear-right, rear-left
FORCES = [0x11, 0x12, 0x13, 0x14]
POSE = 0x21
WHEEL_RADIUS_M, HALF_TRACK_M = 0.10, 0.22
RADIUS_M = 1.5
# vendor-rpm units: motor rpm behind 30:1, 4096 increments per motor turn.
GEAR, COUNTS_PER_REV = 30.0, 4096
RPM_PER_RAD_S = GEAR * 60.0 / (2 * math.pi)
INCREMENTS_PER_RAD = GEAR * COUNTS_PER_REV / (2 * math.pi)

network = canopen.Network()
network.connect(interface="socketcan", channel=bus)
lock = threading.Lock()


def restart_on_reset(node):
    """NMT reset (communication or node): python-canopen's slave stays INITIALISING without a
    boot-up; a device announces itself and enters pre-operational."""
    def on_nmt(can_id, data, timestamp):
        command, target = data[0], data[1]
        if target in (0, node.id) and command in (0x81, 0x82):
            node.nmt.send_command(0x82)   # boot-up (0x700 + id, [0])
            node.nmt.send_command(0x80)   # pre-operational
    network.subscribe(0, on_nmt)


class Drive:
    """CiA 402 on a LocalNode: state from the controlword, target at SYNC."""

    def __init__(self, node_id):
        self.node = canopen.LocalNode(node_id, drive_eds)
        network.add_node(self.node)
        restart_on_reset(self.node)
        self.state = "SWITCH ON DISABLED"
        self.controlword = 0
        self.target_counts = 0
        self.speed_rad_s = 0.0
        self.angle_rad = 0.0
        self.configured = False
        self.node.add_read_callback(self.on_read)

    def statusword(self):
        return {"SWITCH ON DISABLED": 0x0240, "READY TO SWITCH ON": 0x0231, "SWITCHED ON": 0x0233,
                "OPERATION ENABLED": 0x0237, "QUICK STOP ACTIVE": 0x0217}[self.state]

    def on_read(self, index, subindex, od):
        if index == 0x6041:
            return self.statusword()
        if index == 0x6061:
            return self.node.data_store.get(0x6060, {}).get(0, b"\x00")[0]
        return None

    def on_controlword(self, word):
        command = word & 0x8F
        s = self.state
        if command & 0x02 == 0 and s != "SWITCH ON DISABLED":
            self.state = "SWITCH ON DISABLED"      # disable voltage
        elif s in ("OPERATION ENABLED",) and command & 0x07 == 0x02:
            self.state = "QUICK STOP ACTIVE"
        elif command & 0x07 == 0x06:
            self.state = "READY TO SWITCH ON"      # shutdown
        elif s == "READY TO SWITCH ON" and command & 0x0F == 0x07:
            self.state = "SWITCHED ON"
        elif s in ("SWITCHED ON", "QUICK STOP ACTIVE") and command & 0x0F == 0x0F:
            self.state = "OPERATION ENABLED"

    def on_rpdo(self, pdo):
        with lock:
            for variable in pdo:
                if variable.index == 0x6040:
                    self.on_controlword(variable.raw)
                elif variable.index == 0x60FF:
                    self.target_counts = variable.raw

    def start(self):
        """NMT start: take the PDO configuration the master wrote."""
        self.node.tpdo.read()
        self.node.rpdo.read()
        self.node.rpdo[1].add_callback(self.on_rpdo)
        self.configured = [hex(v.index) for v in self.node.tpdo[1]]

    def on_sync(self, dt_s):
        applied = self.target_counts / RPM_PER_RAD_S if self.state == "OPERATION ENABLED" else 0.0
        self.speed_rad_s = applied                # an ideal wheel: it turns as it is told
        self.angle_rad += applied * dt_s
        # The encoder counter wraps as an i32 does.
        position = (round(self.angle_rad * INCREMENTS_PER_RAD) + (1 << 31)) % (1 << 32) - (1 << 31)
        values = {0x6041: self.statusword(), 0x606C: round(self.speed_rad_s * RPM_PER_RAD_S),
                  0x6064: position, 0x6077: 0}
        for number in (1, 2):
            pdo = self.node.tpdo[number]
            if not pdo.enabled or pdo.trans_type is None or pdo.trans_type > 240:
                continue
            for variable in pdo:
                variable.raw = values.get(variable.index, 0)
            pdo.transmit()


drives = [Drive(n) for n in DRIVES]
sensors = []
for n in FORCES:
    node = canopen.LocalNode(n, force_eds)
    network.add_node(node)
    restart_on_reset(node)
    node.tpdo.read(from_od=True)
    sensors.append(node)
pose = canopen.LocalNode(POSE, pose_eds)
network.add_node(pose)
restart_on_reset(pose)
pose.tpdo.read(from_od=True)

# The controller's circle starts at the origin heading along x, its centre at (0, R).
x, y, heading = 0.0, 0.0, 0.0
syncs = 0
last_sync = None
travelled_rad = 0.0
enabled_s = 0.0
max_radial_error_m = 0.0
tracking_since = None
started = []


def on_nmt_start(can_id, data, timestamp):
    if data[0] == 0x01:
        for drive in drives:
            if drive.node.id == data[1] or data[1] == 0:
                drive.start()
        started.append(time.monotonic())


network.subscribe(0, on_nmt_start)


def on_sync(can_id, data, timestamp):
    global x, y, heading, syncs, last_sync, travelled_rad, enabled_s, max_radial_error_m, tracking_since
    now = time.monotonic()
    dt_s = 0.0 if last_sync is None else min(now - last_sync, 0.1)
    last_sync = now
    syncs += 1
    with lock:
        for drive in drives:
            drive.on_sync(dt_s)
        right = 0.5 * (drives[1].speed_rad_s + drives[2].speed_rad_s)
        left = 0.5 * (drives[0].speed_rad_s + drives[3].speed_rad_s)
    v = WHEEL_RADIUS_M * (right + left) / 2
    w = WHEEL_RADIUS_M * (right - left) / (2 * HALF_TRACK_M)
    x += v * math.cos(heading) * dt_s
    y += v * math.sin(heading) * dt_s
    heading += w * dt_s
    if all(d.state == "OPERATION ENABLED" for d in drives):
        tracking_since = tracking_since or now
        enabled_s += dt_s
        travelled_rad += abs(w) * dt_s
        if now - tracking_since > 2.0:
            max_radial_error_m = max(max_radial_error_m, abs(math.hypot(x, y - RADIUS_M) - RADIUS_M))
    if syncs % 5 == 0:
        for node in sensors:
            pdo = node.tpdo[1]
            for variable in pdo:
                variable.raw = 4000 if variable.index == 0x2100 else 0
            pdo.transmit()
        p1, p2 = pose.tpdo[1], pose.tpdo[2]
        for variable in p1:
            variable.raw = round((x if variable.subindex == 1 else y) * 1e6)
        for variable in p2:
            variable.raw = {3: round(math.atan2(math.sin(heading), math.cos(heading)) * 1e6), 4: 0,
                            5: (syncs // 5) & 0xFF}[variable.subindex]
        p1.transmit()
        p2.transmit()


network.subscribe(0x80, on_sync)
# The nodes answer from here on: the bench may start the master.
print("ready", flush=True)
end = time.monotonic() + duration_s
while time.monotonic() < end:
    time.sleep(0.05)
network.disconnect()
print(json.dumps({
    "syncs": syncs,
    "started": bool(started),
    "tpdo1_configured": drives[0].configured,
    "tracked_s": round(enabled_s, 2),
    "travelled_rad": round(travelled_rad, 3),
    "max_radial_error_m": round(max_radial_error_m, 4),
    "states": [d.state for d in drives],
    # What the controller wrote to 0x2010 (a text: segmented download).
    "labels": [bytes(d.node.data_store.get(0x2010, {}).get(0, b"")).decode() for d in drives],
}), flush=True)
