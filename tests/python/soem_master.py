"""SOEM (through pysoem) as the EtherCAT MainDevice of the emulated segment.

Run inside the network namespace, on the MainDevice's end of the veth pair:

    python3 soem_master.py IFACE CYCLES [ESI [gyro]]

Brings the segment up as SOEM's own examples do (config_init, config_map, SAFEOP, OP), runs
CYCLES process-data cycles at 1 ms checking the working counter on each, reads identities and
drive objects by CoE SDO, enables one drive through its controlword and commands a velocity,
and prints one JSON object with what it saw. With an ESI file, also checks that what SOEM read
from each SubDevice's SII (identity, name) and mapped (process data sizes) is what the ESI says.
With `gyro`, the segment is the robot's with its yaw-rate gyro (a tenth SubDevice): its rate and
integrated angle are read every cycle and checked against each other.
Exit code 0 when every check passed.
"""

import json
import struct
import sys
import time
import xml.etree.ElementTree as ElementTree

import pysoem

import soem_bring_up

iface = sys.argv[1]
cycles = int(sys.argv[2]) if len(sys.argv) > 2 else 1000
esi_path = sys.argv[3] if len(sys.argv) > 3 else None
with_gyro = len(sys.argv) > 4 and sys.argv[4] == "gyro"
sub_devices = 10 if with_gyro else 9
report = {"checks": {}}
# How long a cycle waits for its frame to come back. The checks are about what comes back (the
# working counter, the data), not how fast: the emulator is a debug build in `cargo test` on a
# loaded 2-core CI machine. The round trips are reported, and benchmarked separately.
RECEIVE_TIMEOUT_US = 50_000


def check(name, ok, detail=None):
    report["checks"][name] = {"ok": bool(ok), "detail": detail}


master = pysoem.Master()
master.open(iface)
try:
    found = master.config_init()
    report["found"] = found
    report["sub_devices"] = [
        {"name": s.name, "vendor": s.man, "product": s.id, "revision": s.rev} for s in master.slaves
    ]
    check("sub_devices_found", found == sub_devices, [found, sub_devices])
    names = [s.name for s in master.slaves]
    check(
        "names_from_the_sii",
        names[:4] == ["CMo-R wheel drive"] * 4
        and names[4:8] == ["CMo-R magnet force sensor"] * 4
        and names[8] == "CMo-R pose source"
        and names[9:] == (["CMo-R yaw-rate gyro"] if with_gyro else []),
        names,
    )
    drive = master.slaves[0]
    # CoE SDO reads: identity and drive objects.
    device_type = struct.unpack("<I", drive.sdo_read(0x1000, 0))[0]
    product = struct.unpack("<I", drive.sdo_read(0x1018, 2))[0]
    name = drive.sdo_read(0x1008, 0).decode()
    check("sdo_identity", device_type == 0x00020192 and product == drive.id, [hex(device_type), hex(product), name])
    check("sdo_device_name", name == "CMo-R wheel drive", name)
    modes = struct.unpack("<I", drive.sdo_read(0x6502, 0))[0]
    check("sdo_supported_modes_csv", modes & (1 << 8) != 0, hex(modes))
    statusword, velocity = struct.unpack("<H", drive.sdo_read(0x6041, 0))[0], struct.unpack("<i", drive.sdo_read(0x606C, 0))[0]
    check("sdo_statusword_and_velocity", statusword & 0x4F == 0x40 and velocity == 0, [hex(statusword), velocity])
    try:
        drive.sdo_read(0x2FFF, 0)
        check("sdo_abort_on_missing_object", False)
    except pysoem.SdoError as error:
        check("sdo_abort_on_missing_object", error.abort_code == 0x06020000, hex(error.abort_code))
    # SDO information: the dictionary as SOEM reads it from the drive (object list, object and
    # entry descriptions), without the ESI.
    dictionary = {}
    for o in drive.od:
        entries = [(e.name.decode(), e.bit_length, e.obj_access) for e in o.entries]
        dictionary[o.index] = {"name": o.name.decode(), "code": o.object_code, "bits": o.bit_length, "entries": entries}
    report["sdo_information_objects"] = len(dictionary)
    check(
        "sdo_information_lists_the_drive_objects",
        dictionary.get(0x60FF, {}).get("bits") == 32
        and dictionary.get(0x60FF, {}).get("code") == 7
        and dictionary.get(0x1018, {}).get("code") == 9
        and len(dictionary.get(0x1018, {}).get("entries", [])) == 5
        # A small mailbox shortens a description's name to what fits (the ESI check, where
        # asked, wants them whole).
        and "Manufacturer device name".startswith(dictionary.get(0x1008, {}).get("name") or "-")
        and len(dictionary.get(0x1008, {}).get("name", "")) >= 8,
        {hex(i): d for i, d in dictionary.items() if i in (0x60FF, 0x1018, 0x1008)},
    )

    io_map_size = master.config_map()
    # Distributed clocks: SOEM measures the propagation delays and sets the offsets, then each
    # drive runs SYNC0 every 1 ms and applies its outputs there.
    check("config_dc_finds_distributed_clocks", master.config_dc(), None)
    for d in master.slaves[:4]:
        d.dc_sync(1, 1_000_000)
    report["io_map_bytes"] = io_map_size
    check("io_map_size", io_map_size == 4 * (6 + 12) + 4 * 6 + 16 + (8 if with_gyro else 0), io_map_size)
    if esi_path:
        esi = {}
        for device in ElementTree.parse(esi_path).iter("Device"):
            kind = device.find("Type")
            bits = lambda tag: sum(int(e.find("BitLen").text) for p in device.findall(tag) for e in p.findall("Entry"))
            esi[int(kind.get("ProductCode")[2:], 16)] = {
                "revision": int(kind.get("RevisionNo")[2:], 16),
                "name": device.find("Name").text,
                "output_bytes": bits("RxPdo") // 8,
                "input_bytes": bits("TxPdo") // 8,
            }
        # The objects SOEM read by SDO information are the ESI's, by index, name and size.
        drive_device = next(
            d for d in ElementTree.parse(esi_path).iter("Device") if int(d.find("Type").get("ProductCode")[2:], 16) == drive.id
        )
        esi_objects = {
            int(o.find("Index").text[2:], 16): (o.find("Name").text, int(o.find("BitSize").text))
            for o in drive_device.iter("Object")
        }
        # An array's or record's size in the ESI has sub-index 0 padded to 16 bits, as
        # configuration tools lay them out; SDO information gives its 8.
        padding = lambda d: 0 if d["code"] == 7 else 8
        seen_objects = {index: (d["name"], d["bits"] + padding(d)) for index, d in dictionary.items()}
        differences = {
            hex(i): {"esi": esi_objects.get(i), "soem": seen_objects.get(i)}
            for i in set(esi_objects) | set(seen_objects)
            if esi_objects.get(i) != seen_objects.get(i)
        }
        check("sdo_information_matches_the_esi", not differences, differences)
        mismatches = []
        for position, s in enumerate(master.slaves):
            described = esi.get(s.id)
            seen = {"revision": s.rev, "name": s.name, "output_bytes": len(s.output), "input_bytes": len(s.input)}
            if described != seen:
                mismatches.append({"position": position, "esi": described, "soem": seen})
        check("esi_matches_what_soem_read_and_mapped", not mismatches, mismatches)
    expected_wkc = master.expected_wkc
    report["expected_wkc"] = expected_wkc
    check("op", soem_bring_up.to_op(master, RECEIVE_TIMEOUT_US) == pysoem.OP_STATE, master.state)

    # Enable drive 0 by its controlword as a master does, from what its statusword says, and
    # command 5 rad/s (5000 in 0.001 rad/s) once operation is enabled. With SYNC0 running the
    # drive applies its outputs at SYNC0 only, which starts 100 ms after dc_sync.
    def controlword_for(statusword):
        state = statusword & 0x6F
        if state == 0x27:
            return 0x000F, 5000  # operation enabled: keep it, move
        if state == 0x23:
            return 0x000F, 0  # switched on: enable operation
        if state == 0x21:
            return 0x0007, 0  # ready to switch on: switch on
        return 0x0006, 0  # switch on disabled (or anything else): shutdown
    statusword = 0
    wkc_ok = 0
    velocities = []
    statuswords = []
    round_trips = []
    gyro_readings = []
    for k in range(cycles):
        controlword, target = controlword_for(statusword)
        drive.output = struct.pack("<Hi", controlword, target)
        sent = time.perf_counter()
        master.send_processdata()
        wkc = master.receive_processdata(RECEIVE_TIMEOUT_US)
        round_trips.append(time.perf_counter() - sent)
        wkc_ok += wkc == expected_wkc
        statusword, velocity, _position, _torque = struct.unpack("<HiiH", drive.input)
        statuswords.append(statusword)
        velocities.append(velocity)
        if with_gyro:
            gyro_readings.append((time.perf_counter(), *struct.unpack("<ii", master.slaves[9].input)))
        time.sleep(0.001)
    report["wkc_ok_cycles"] = wkc_ok
    round_trips.sort()
    report["round_trip_us"] = {
        "p50": round(1e6 * round_trips[len(round_trips) // 2], 1),
        "p99": round(1e6 * round_trips[int(len(round_trips) * 0.99)], 1),
    }
    check("every_cycle_has_the_expected_wkc", wkc_ok == cycles, [wkc_ok, cycles, expected_wkc])
    check("drive_operation_enabled", statuswords[-1] & 0x6F == 0x27, hex(statuswords[-1]))
    report["last_velocity"] = velocities[-1]
    check("velocity_comes_back_from_the_plant", abs(velocities[-1] - 5000) < 250, velocities[-1])
    forces = struct.unpack("<hhh", master.slaves[4].input)
    check("force_sensor_reads_a_holding_force", all(f > 0 for f in forces), forces)
    if with_gyro:
        # The second half of the run (OP and the drive moving): the integrated angle's change
        # over it against the mean of the rates read, both in the gyro's own counts.
        half = gyro_readings[len(gyro_readings) // 2 :]
        (t0, _, angle0), (t1, _, angle1) = half[0], half[-1]
        turned_rad = ((angle1 - angle0 + 2**31) % 2**32 - 2**31) * 1e-6
        mean_rate = sum(rate for _, rate, _ in half[1:]) / (len(half) - 1) * 1e-6
        report["gyro"] = {"turned_rad": turned_rad, "seconds": t1 - t0, "mean_rate_rad_s": mean_rate}
        check("gyro_angle_advances", turned_rad != 0.0, report["gyro"])
        check("gyro_rate_is_its_angles_slope", abs(turned_rad / (t1 - t0) - mean_rate) < 0.05, report["gyro"])
    master.state = pysoem.INIT_STATE
    master.write_state()
finally:
    master.close()

report["passed"] = all(c["ok"] for c in report["checks"].values())
print(json.dumps(report))
sys.exit(0 if report["passed"] else 1)
