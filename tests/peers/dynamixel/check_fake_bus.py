#!/usr/bin/env python3
"""ROBOTIS's own Dynamixel SDK (PyPI `dynamixel-sdk` 4.x) against xneck's fake bus.

Checks that `xneck-fake-dynamixel` follows Protocol 2.0 as ROBOTIS's code reads it, not only
as xneck's link does: ping every id, read each model number, write Torque Enable, Sync Write
Goal Current, Sync Read the present values (current, velocity, position) of the actuators and
the encoder boards' angle, Bulk Read the same, read back a negative current (the SDK's own
byte stuffing on the reply path when the bytes form FF FF FD), Fast Sync Read (0x8A, the SDK's
`GroupSyncRead.fastSyncRead`: one status packet carrying every device's block, whose CRC the
SDK checks) the present block of actuators and boards, and the Bus Watchdog (98): a servo that
hears nothing for longer stops (Goal Current 0, Bus Watchdog -1) and refuses Goal Current with
a Data Range Error until 0 is written there.

Usage: check_fake_bus.py PORT [BAUD]. Prints one line per check and `N passed, N failed`;
exits 1 on any failure. Run by `.ci/dynamixel-sdk`, which sets up the virtual environment
and the fake bus (see docs/dynamixel.md).
"""
import sys
import time

from dynamixel_sdk import (
    COMM_SUCCESS,
    GroupBulkRead,
    GroupSyncRead,
    GroupSyncWrite,
    PacketHandler,
    PortHandler,
)

ACTUATORS = {1: 1020, 2: 1020}  # XM430-W350
BOARDS = {11: 0x5A00, 12: 0x5A00}  # the fake's 14-bit encoder boards
TORQUE_ENABLE, BUS_WATCHDOG, GOAL_CURRENT, PRESENT_CURRENT, PRESENT_POSITION = 64, 98, 102, 126, 132
DATA_RANGE_ERROR = 4

passed, failed = 0, 0


def check(name, ok, detail=""):
    global passed, failed
    if ok:
        passed += 1
        print(f"ok   {name}")
    else:
        failed += 1
        print(f"FAIL {name} {detail}")


def signed16(v):
    return v - 0x10000 if v & 0x8000 else v


def main():
    port_name = sys.argv[1]
    baud = int(sys.argv[2]) if len(sys.argv) > 2 else 1000000
    port = PortHandler(port_name)
    packets = PacketHandler(2.0)
    check("open the port", port.openPort())
    check(f"set {baud} baud", port.setBaudRate(baud))

    for dxl_id, model in {**ACTUATORS, **BOARDS}.items():
        found, result, error = packets.ping(port, dxl_id)
        check(f"ping id {dxl_id}", result == COMM_SUCCESS and error == 0, packets.getTxRxResult(result))
        check(f"ping id {dxl_id}: model {model}", found == model, f"got {found}")
        number, result, error = packets.read2ByteTxRx(port, dxl_id, 0)
        check(f"read Model Number of id {dxl_id}", result == COMM_SUCCESS and number == model, f"got {number}")

    found, result, _ = packets.ping(port, 99)
    check("no reply from an absent id", result != COMM_SUCCESS)

    for dxl_id in ACTUATORS:
        result, error = packets.write1ByteTxRx(port, dxl_id, TORQUE_ENABLE, 1)
        check(f"Torque Enable id {dxl_id}", result == COMM_SUCCESS and error == 0, packets.getTxRxResult(result))

    goals = {1: 123, 2: -1}  # -1 is FF FF: the reply's FF FF FF .. exercises stuffing
    write = GroupSyncWrite(port, packets, GOAL_CURRENT, 2)
    for dxl_id, goal in goals.items():
        write.addParam(dxl_id, list((goal & 0xFFFF).to_bytes(2, "little")))
    check("Sync Write Goal Current", write.txPacket() == COMM_SUCCESS)

    read = GroupSyncRead(port, packets, PRESENT_CURRENT, 10)
    for dxl_id in ACTUATORS:
        read.addParam(dxl_id)
    result = read.txRxPacket()
    check("Sync Read present block 126..135", result == COMM_SUCCESS, packets.getTxRxResult(result))
    for dxl_id, goal in goals.items():
        check(f"id {dxl_id}: data available", read.isAvailable(dxl_id, PRESENT_CURRENT, 10))
        current = signed16(read.getData(dxl_id, PRESENT_CURRENT, 2))
        check(f"id {dxl_id}: Present Current = Goal Current", current == goal, f"got {current}, wrote {goal}")

    read = GroupSyncRead(port, packets, PRESENT_POSITION, 2)
    for dxl_id in BOARDS:
        read.addParam(dxl_id)
    result = read.txRxPacket()
    check("Sync Read encoder boards at 132", result == COMM_SUCCESS, packets.getTxRxResult(result))
    for dxl_id in BOARDS:
        counts = read.getData(dxl_id, PRESENT_POSITION, 2)
        check(f"board {dxl_id}: 14-bit angle", 0 <= counts < 16384, f"got {counts}")

    bulk = GroupBulkRead(port, packets)
    for dxl_id in ACTUATORS:
        bulk.addParam(dxl_id, PRESENT_CURRENT, 2)
    for dxl_id in BOARDS:
        bulk.addParam(dxl_id, PRESENT_POSITION, 2)
    result = bulk.txRxPacket()
    check("Bulk Read actuators and boards", result == COMM_SUCCESS, packets.getTxRxResult(result))
    current = signed16(bulk.getData(2, PRESENT_CURRENT, 2))
    check("Bulk Read: id 2's current", current == goals[2], f"got {current}")

    fast = GroupSyncRead(port, packets, PRESENT_CURRENT, 10)
    for dxl_id in {**ACTUATORS, **BOARDS}:
        fast.addParam(dxl_id)
    result = fast.fastSyncRead()
    check("Fast Sync Read present block of actuators and boards", result == COMM_SUCCESS,
          packets.getTxRxResult(result))
    for dxl_id, goal in goals.items():
        check(f"Fast Sync Read: id {dxl_id} available", fast.isAvailable(dxl_id, PRESENT_CURRENT, 10))
        current = signed16(fast.getData(dxl_id, PRESENT_CURRENT, 2))
        check(f"Fast Sync Read: id {dxl_id}'s Present Current", current == goal, f"got {current}, wrote {goal}")
    for dxl_id in BOARDS:
        counts = fast.getData(dxl_id, PRESENT_POSITION, 2)
        check(f"Fast Sync Read: board {dxl_id}'s 14-bit angle", 0 <= counts < 16384, f"got {counts}")

    # Bus Watchdog: 1 unit (20 ms) on id 1, then 100 ms of silence.
    result, error = packets.write1ByteTxRx(port, 1, BUS_WATCHDOG, 1)
    check("Bus Watchdog 20 ms on id 1", result == COMM_SUCCESS and error == 0, packets.getTxRxResult(result))
    time.sleep(0.1)
    value, result, _ = packets.read1ByteTxRx(port, 1, BUS_WATCHDOG)
    check("Bus Watchdog error after 100 ms of silence (-1)", result == COMM_SUCCESS and value == 0xFF, f"got {value}")
    goal, result, _ = packets.read2ByteTxRx(port, 1, GOAL_CURRENT)
    check("the servo stopped: Goal Current 0", result == COMM_SUCCESS and goal == 0, f"got {goal}")
    result, error = packets.write2ByteTxRx(port, 1, GOAL_CURRENT, 50)
    check("Goal Current refused with a Data Range Error", result == COMM_SUCCESS and error == DATA_RANGE_ERROR,
          f"error {error}")
    result, error = packets.write1ByteTxRx(port, 1, BUS_WATCHDOG, 0)
    check("Bus Watchdog 0 clears the error", result == COMM_SUCCESS and error == 0, packets.getTxRxResult(result))
    result, error = packets.write2ByteTxRx(port, 1, GOAL_CURRENT, 50)
    check("Goal Current taken again", result == COMM_SUCCESS and error == 0, f"error {error}")
    current, result, _ = packets.read2ByteTxRx(port, 1, PRESENT_CURRENT)
    check("Present Current follows again", result == COMM_SUCCESS and current == 50, f"got {current}")

    for dxl_id in ACTUATORS:
        packets.write1ByteTxRx(port, dxl_id, TORQUE_ENABLE, 0)
    port.closePort()
    print(f"{passed} passed, {failed} failed")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
