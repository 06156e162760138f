"""A new model's transfer over the link (docs/protocol.md, "Positions"): MODEL_BEGIN opens the upload file,
each MODEL_CHUNK is written to flash as it comes (never held in RAM whole), and MODEL_COMMIT closes it and
checks its size and CRC; positioning.Positioner.commit then loads the model.

positioning.Positioner imports this module at a transfer's first command and holds it while the transfer
lasts; it lets it go once the transfer ends (committed, refused or aborted), before a committed model
loads, so that its code (about 1.5 KB on the 32-bit port) is off the heap the model and the firmware
share between transfers.
"""

from binascii import crc32

import mlpq
import positioning
import wire


def begin(pos, seq, size, crc):
    """MODEL_BEGIN: a transfer of size bytes whose CRC-32 is crc (one still open is aborted)."""
    pos.abort_upload()
    if size <= 0 or size > mlpq.MAX_BYTES:
        return pos.node.error(seq, wire.BAD_ARGUMENT, "model of " + str(size) + " bytes refused")
    path = positioning.UPLOAD_PATH
    try:
        f = open(path, "wb")
    except OSError as e:
        return pos.node.error(seq, wire.SENSOR_FAILURE, "cannot write " + path + ": " + str(e))
    pos.upload = [size, crc, 0, f, 0]  # ... and the length of the last chunk (a resend is acked again)
    pos.node.ack(seq)


def chunk(pos, seq, offset, data):
    """MODEL_CHUNK: data at offset, the next bytes of the transfer (the last chunk again is acked again)."""
    up = pos.upload
    if up is not None and offset + len(data) == up[2] and len(data) == up[4]:
        return pos.node.ack(seq)  # the last chunk again (its ACK was lost): already written
    if up is None or offset != up[2] or offset + len(data) > up[0]:
        return pos.node.error(
            seq, wire.BAD_ARGUMENT, "MODEL_CHUNK out of order or outside the announced model"
        )
    try:
        pos.node.board.flash_write(up[3], data)
    except OSError as e:
        pos.abort_upload()
        return pos.node.error(
            seq, wire.SENSOR_FAILURE, "cannot write " + positioning.UPLOAD_PATH + ": " + str(e)
        )
    up[2] += len(data)
    up[4] = len(data)
    pos.node.ack(seq)


def complete(pos, seq):
    """MODEL_COMMIT's checks: True when the file holds the announced bytes (size and CRC), for the caller to
    load; else the refusal is sent (the file removed) and False."""
    up = pos.upload
    if up is None:
        pos.node.error(seq, wire.BAD_ARGUMENT, "MODEL_COMMIT without MODEL_BEGIN")
        return False
    up[3].close()
    pos.upload = None
    if up[2] != up[0] or _file_crc(positioning.UPLOAD_PATH) != up[1]:
        positioning.remove(positioning.UPLOAD_PATH)
        pos.node.error(
            seq, wire.BAD_FRAME, "model transfer corrupted (size or CRC mismatch); previous model kept"
        )
        return False
    return True


def _file_crc(path, block=256):
    """CRC-32 of a file, read in blocks into one buffer."""
    buf = bytearray(block)
    view = memoryview(buf)
    crc = 0
    with open(path, "rb") as f:
        while True:
            n = f.readinto(buf)
            if not n:
                return crc & 0xFFFFFFFF
            crc = crc32(view[:n], crc)
