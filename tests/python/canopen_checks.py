"""What the python-canopen master scripts share: the first failed check ends the run with what
was seen, and the steps every node is put through (boot-up after a reset, every EDS entry read
by SDO)."""

import json
import sys
import threading

import canopen


class Checks:
    """What a script has seen so far; `check` prints it and exits 1 on the first failure."""

    def __init__(self):
        self.seen = {}

    def check(self, condition, what):
        if not condition:
            print(json.dumps({"failed": what, "seen": self.seen}), flush=True)
            sys.exit(1)


def booted_after_reset(node, timeout_s=5):
    """Reset the node's communication and wait for its boot-up. The callback listens before
    the reset is sent: the node may answer before `wait_for_bootup` would start listening."""
    booted = threading.Event()
    node.nmt.add_heartbeat_callback(lambda state: booted.set() if state == 0 else None)
    node.nmt.state = "RESET COMMUNICATION"
    return booted.wait(timeout_s)


def read_every_entry(node):
    """Upload every readable entry of the node's EDS by SDO (texts by segmented upload); how
    many were read."""
    read = 0
    for obj in node.object_dictionary.values():
        variables = [obj] if isinstance(obj, canopen.objectdictionary.ODVariable) else list(obj.values())
        for variable in variables:
            if "w" in variable.access_type and "r" not in variable.access_type:
                continue
            node.sdo.upload(variable.index, variable.subindex)
            read += 1
    return read
