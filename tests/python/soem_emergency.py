"""SOEM (through pysoem) meeting a drive fault and its CoE emergencies.

Run inside the network namespace, on the MainDevice's end of the veth pair:

    python3 soem_emergency.py IFACE SECONDS

Brings the segment to OP, enables drive 0 by its controlword and runs it at 2 rad/s, cycling
process data at 1 ms and polling drive 0's mailbox every 10 cycles (pysoem's mbx_receive, as
its documentation has one check for emergencies). The emulator's configuration faults the drive
(over-current) after a while; 100 cycles into *fault* this script reads 0x603F by SDO, then
resets the fault. Prints one JSON object: the emergencies SOEM handed to pysoem's emergency
callback (with the cycle), the drive's states in runs, the error code read, and the velocity
the drive reported in fault.
"""

import json
import struct
import sys
import time

import pysoem

import soem_bring_up

iface = sys.argv[1]
seconds = float(sys.argv[2])
RECEIVE_TIMEOUT_US = 50_000


def state_of(statusword):
    if statusword & 0x4F == 0x08:
        return "fault"
    if statusword & 0x4F == 0x0F:
        return "fault_reaction_active"
    return {0x27: "operation_enabled", 0x23: "switched_on", 0x21: "ready_to_switch_on"}.get(
        statusword & 0x6F, "switch_on_disabled" if statusword & 0x4F == 0x40 else hex(statusword)
    )


master = pysoem.Master()
master.open(iface)
try:
    found = master.config_init()
    master.config_map()
    drive = master.slaves[0]
    emergencies = []
    cycle = 0
    drive.add_emergency_callback(
        lambda e: emergencies.append({"cycle": cycle, "error_code": e.error_code, "error_reg": e.error_reg})
    )
    state = soem_bring_up.to_op(master, RECEIVE_TIMEOUT_US)
    statusword = 0
    states = []
    fault_cycles = 0
    error_code_read = None
    fault_velocities = []
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        current = state_of(statusword)
        if current == "fault":
            fault_cycles += 1
        if current == "fault" and fault_cycles == 100:
            error_code_read = struct.unpack("<H", drive.sdo_read(0x603F, 0))[0]
        if current == "fault":
            controlword, target = (0x0080, 0) if fault_cycles >= 100 else (0x0000, 0)
        elif current == "operation_enabled":
            controlword, target = 0x000F, 2000
        elif current == "switched_on":
            controlword, target = 0x000F, 0
        elif current == "ready_to_switch_on":
            controlword, target = 0x0007, 0
        else:
            controlword, target = 0x0006, 0
        drive.output = struct.pack("<Hi", controlword, target)
        master.send_processdata()
        master.receive_processdata(RECEIVE_TIMEOUT_US)
        statusword, velocity, _position, _torque = struct.unpack("<HiiH", drive.input)
        now = state_of(statusword)
        if not states or states[-1][0] != now:
            states.append([now, 1])
        else:
            states[-1][1] += 1
        if now == "fault":
            fault_velocities.append(velocity)
        if cycle % 10 == 0:
            drive.mbx_receive()
        cycle += 1
        time.sleep(0.001)
    print(
        json.dumps(
            {
                "found": found,
                "op": state == pysoem.OP_STATE,
                "emergencies": emergencies,
                "states": states,
                "error_code_read": error_code_read,
                "max_abs_velocity_in_fault": max((abs(v) for v in fault_velocities), default=None),
            }
        )
    )
finally:
    master.close()
