#!/usr/bin/env python3
"""Reference Modbus RTU frames for the ZLAC8015D codec, built by an independent implementation.

pymodbus (https://pypi.org/project/pymodbus/) builds every frame, with its own PDU classes and its RTU
framer (its own CRC), and decodes each frame back as a check of itself. The Rust test
`tests/integration/motor_modbus_reference.rs` encodes the same messages with `motor::zlac8015d` and compares the
bytes, and decodes pymodbus's bytes and compares the fields.

Usage (the peers' virtualenv has pymodbus; not needed by CI):
    ~/.cache/orchard-peers/bin/python tools/motor_modbus_reference.py > fixtures/motor/modbus_pymodbus.txt

Line format:
    request|response  read_holding|write_single|write_multiple|exception  key=value ...  :  hex bytes
with values decimal and lists comma-separated.
"""

import random
import sys

import pymodbus
import pymodbus.pdu.register_message as rm
from pymodbus.framer import FramerRTU
from pymodbus.pdu import DecodePDU, ExceptionResponse

SEED = 20240325
client = FramerRTU(DecodePDU(False))  # decodes responses
server = FramerRTU(DecodePDU(True))  # decodes requests


def hexs(b):
    return " ".join(f"{x:02X}" for x in b)


def check(framer, frame, slave):
    used, pdu = framer.handleFrame(frame, 0, 0)
    assert used == len(frame) and pdu is not None and pdu.dev_id == slave, (frame.hex(), used, pdu)
    return pdu


def emit(direction, kind, fields, frame):
    text = " ".join(f"{k}={v}" for k, v in fields)
    print(f"{direction} {kind} {text} : {hexs(frame)}")


def read_request(slave, address, count):
    frame = client.buildFrame(rm.ReadHoldingRegistersRequest(dev_id=slave, address=address, count=count))
    pdu = check(server, frame, slave)
    assert (pdu.address, pdu.count) == (address, count)
    emit("request", "read_holding", [("slave", slave), ("address", address), ("count", count)], frame)


def write_single_request(slave, address, value):
    frame = client.buildFrame(rm.WriteSingleRegisterRequest(dev_id=slave, address=address, registers=[value]))
    pdu = check(server, frame, slave)
    assert (pdu.address, pdu.registers) == (address, [value])
    emit("request", "write_single", [("slave", slave), ("address", address), ("value", value)], frame)


def write_multiple_request(slave, address, values):
    frame = client.buildFrame(rm.WriteMultipleRegistersRequest(dev_id=slave, address=address, registers=values))
    pdu = check(server, frame, slave)
    assert (pdu.address, pdu.registers) == (address, values)
    emit("request", "write_multiple", [("slave", slave), ("address", address), ("values", ",".join(map(str, values)))], frame)


def read_response(slave, values):
    frame = server.buildFrame(rm.ReadHoldingRegistersResponse(dev_id=slave, registers=values))
    pdu = check(client, frame, slave)
    assert pdu.registers == values
    emit("response", "read_holding", [("slave", slave), ("values", ",".join(map(str, values)))], frame)


def write_single_response(slave, address, value):
    frame = server.buildFrame(rm.WriteSingleRegisterResponse(dev_id=slave, address=address, registers=[value]))
    pdu = check(client, frame, slave)
    assert (pdu.address, pdu.registers) == (address, [value])
    emit("response", "write_single", [("slave", slave), ("address", address), ("value", value)], frame)


def write_multiple_response(slave, address, count):
    frame = server.buildFrame(rm.WriteMultipleRegistersResponse(dev_id=slave, address=address, count=count))
    pdu = check(client, frame, slave)
    assert (pdu.address, pdu.count) == (address, count)
    emit("response", "write_multiple", [("slave", slave), ("address", address), ("count", count)], frame)


def exception(slave, function, code):
    frame = server.buildFrame(ExceptionResponse(function, code, device_id=slave))
    pdu = check(client, frame, slave)
    assert pdu.exception_code == code
    emit("response", "exception", [("slave", slave), ("function", function), ("code", code)], frame)


def main():
    print(f"# Modbus RTU frames built and re-decoded by pymodbus {pymodbus.__version__} (tools/motor_modbus_reference.py, seed {SEED})")
    # the ZLAC8015D conversation of docs/specs/motor.md §1.7
    write_single_request(1, 0x200D, 3)  # velocity mode
    write_single_request(1, 0x200E, 0x08)  # enable
    write_single_request(1, 0x200E, 0x07)  # stop
    write_single_request(1, 0x200E, 0x05)  # emergency stop
    write_single_request(1, 0x200E, 0x06)  # clear alarm
    write_multiple_request(1, 0x2088, [100, 0x10000 - 100])  # L = +100 rpm, R = -100 rpm
    write_multiple_request(1, 0x2080, [500, 500])  # accel
    read_request(1, 0x20AB, 2)  # actual speed
    read_request(1, 0x20A5, 2)  # faults
    read_request(1, 0x20A7, 4)  # position
    read_response(1, [0, 0x0004])  # right motor over-current
    read_response(1, [1000, 0x10000 - 1000])  # +100.0 / -100.0 rpm
    write_single_response(1, 0x200E, 0x08)
    write_multiple_response(1, 0x2088, 2)
    exception(1, 0x03, 0x02)
    exception(1, 0x10, 0x03)

    rnd = random.Random(SEED)
    for _ in range(300):
        slave = rnd.randint(1, 247)
        address = rnd.randint(0, 0xFFFF)
        n = rnd.randint(1, 16)
        values = [rnd.randint(0, 0xFFFF) for _ in range(n)]
        kind = rnd.randrange(7)
        if kind == 0:
            read_request(slave, address, rnd.randint(1, 125))
        elif kind == 1:
            write_single_request(slave, address, values[0])
        elif kind == 2:
            write_multiple_request(slave, address, values)
        elif kind == 3:
            read_response(slave, values)
        elif kind == 4:
            write_single_response(slave, address, values[0])
        elif kind == 5:
            write_multiple_response(slave, address, rnd.randint(1, 123))
        else:
            exception(slave, rnd.choice([0x03, 0x06, 0x10]), rnd.randint(1, 11))


if __name__ == "__main__":
    sys.exit(main())
