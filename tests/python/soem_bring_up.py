"""SOEM's bring-up of the emulated segment to OP, as SOEM's own examples do it: shared by the
scripts that drive the segment with pysoem."""

import pysoem


def to_op(master, receive_timeout_us):
    """SAFEOP, one cycle of process data, then OP while cycling; returns the state reached."""
    master.state_check(pysoem.SAFEOP_STATE, 50000)
    if master.state != pysoem.SAFEOP_STATE:
        return master.state
    master.send_processdata()
    master.receive_processdata(receive_timeout_us)
    master.state = pysoem.OP_STATE
    master.write_state()
    for _ in range(200):
        master.send_processdata()
        master.receive_processdata(receive_timeout_us)
        if master.state_check(pysoem.OP_STATE, 5000) == pysoem.OP_STATE:
            break
    return master.state
