"""A test controller that talks (hal.contract's radio), for the message tests and the replay.

Every step it sends one message of 5..8 bytes (its id, the tick, what it has heard), every fifth
step two more (the third is refused: OUTBOX_SIZE is 2); every other step it reads its whole
inbox (so a crowd overflows it) and folds each message's sender, distance and bytes into a
checksum that steers drive() and led(): a replay that served a wrong message, a wrong sender or
distance, or a wrong send() result diverges at the next actuator call.

Firmware rules: MicroPython-compatible, integers only, no allocation in step(). The MicroPython
tests copy it to /firmware/radio_chat.py.
"""

from hal.contract import MSG_MAX, require_radio


class RadioChat:
    NAME = "radio-chat"

    def __init__(self, hal, params):
        require_radio(hal, "radio-chat")
        self.hal = hal
        self.tx = bytearray(MSG_MAX)
        self.rx = bytearray(MSG_MAX)
        self.me = hal.radio_id()
        self.heard = 0  # messages received since boot
        self.refused = 0  # send() calls that returned 0
        self.mix = 0  # checksum of everything received, 16 bits
        self.state = 0

    def step(self):
        hal = self.hal
        t = hal.ticks()
        tx = self.tx
        tx[0] = self.me & 255
        tx[1] = t & 255
        tx[2] = (t >> 8) & 255
        tx[3] = self.heard & 255
        tx[4] = self.mix & 255
        tx[5] = (self.mix >> 8) & 255
        tx[6] = 0xA5
        tx[7] = 0x5A
        ok = hal.send(tx, 5 + (t & 3))
        if t % 5 == 0:
            ok += hal.send(tx, 1)
            ok += hal.send(tx, 2)
            self.refused += 3 - ok
        if t & 1 == 0:
            rx = self.rx
            mix = self.mix
            while True:
                m = hal.recv(rx)
                if m == 0:
                    break
                acc = mix * 31 + hal.recv_from() * 7 + hal.recv_distance() + m
                for k in range(m):
                    acc += rx[k]
                mix = acc & 0xFFFF
                self.heard += 1
            self.mix = mix
        over = hal.recv_overflow()
        self.state = (self.heard + over) & 255
        hal.drive(20 + (self.mix & 15), (((self.mix >> 4) & 63) - 32) * 10 + (over & 7))
        hal.led(self.heard % 7)  # 0..6: never the host's fault colour
