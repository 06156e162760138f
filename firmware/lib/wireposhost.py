"""The host's half of the positioning part of the wire protocol (docs/protocol.md, "Positions"): the
POSITION payload's decoder and the encoder of the positioning COMMANDs' arguments. wirepos.py holds what a
node needs (the commands' decoder, the POSITION encoder, the flags); `magfuse board install` leaves this
file off the board (magfuse.board.HOST_ONLY), as wirehost.

    data = wireposhost.pack_command(wirepos.CMD_MODEL_BEGIN, {"size": 3800, "crc": 0x1234abcd})
    wire.encode(wire.COMMAND, seq, {"cmd": wirepos.CMD_MODEL_BEGIN, "data": data})
    wireposhost.unpack_position(payload)     # the POSITION dict of a POSITION frame's payload
"""

import struct

try:  # the host imports this file as magfuse.fw.wireposhost, MicroPython as the top-level wireposhost
    from . import wirepos
except ImportError:
    import wirepos


def unpack_position(payload):
    """The POSITION dict of a payload; ValueError when it is not one."""
    if len(payload) != wirepos.POSITION_SIZE:
        raise ValueError(
            "POSITION payload of " + str(len(payload)) + " bytes, expected " + str(wirepos.POSITION_SIZE)
        )
    seq, t, x, y, cxx, cxy, cyy, flags, missing = struct.unpack(wirepos._POS, payload)
    return {
        "seq": seq,
        "t_ms": t,
        "x_m": x / 1000.0,
        "y_m": y / 1000.0,
        "cov": (cxx, cxy, cyy),
        "flags": flags,
        "missing": missing,
    }


def pack_command(cmd, args):
    """The argument bytes of a positioning COMMAND (sent as wire's {"cmd": cmd, "data": bytes})."""
    if cmd == wirepos.CMD_MODEL_BEGIN:
        return struct.pack(
            "<II", wirepos._u(args["size"], 4294967295, "size"), wirepos._u(args["crc"], 4294967295, "crc")
        )
    if cmd == wirepos.CMD_MODEL_CHUNK:
        data = bytes(args["data"])
        if len(data) > wirepos.MAX_CHUNK:
            raise ValueError("chunk longer than " + str(wirepos.MAX_CHUNK))
        return struct.pack("<I", wirepos._u(args["offset"], 4294967295, "offset")) + data
    if cmd == wirepos.CMD_MODEL_COMMIT:
        return b""
    if cmd == wirepos.CMD_POSITION_MODE:
        flags = (wirepos.MODE_TEXT if args["text"] else 0) | (
            wirepos.MODE_FINGERPRINTS if args.get("fingerprints") else 0
        )
        flags |= wirepos.MODE_FILTER if args.get("filter") else 0
        return struct.pack("<HB", wirepos._u(args["rate_dhz"], 65535, "rate_dhz"), flags)
    if cmd == wirepos.CMD_SET_ODOMETRY:
        v = [
            int(round(args["dx_m"] * 1000)),
            int(round(args["dy_m"] * 1000)),
            int(round(args["dtheta_rad"] * 1000)),
        ]
        for k in v:
            if k < -32767 or k > 32767:
                raise ValueError("odometry displacement out of range (32.767 m, 32.767 rad at most)")
        return struct.pack("<hhhH", v[0], v[1], v[2], wirepos._u(args["age_ms"], 65535, "age_ms"))
    raise ValueError("not a positioning command: " + str(cmd))
