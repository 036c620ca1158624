# main.py: one robot's firmware on a MicroPython board, written by `lcn export`.
#
# The board runs this file at boot. It builds a HAL for this board (hal.contract's calls: floor
# sensors A/B/C on ADCs, the contact sensor D on two pins, two motors on PWM, the LED, the
# Q-table store in a file) and steps the controller at TICK_HZ (30 Hz). What a robot cannot sense
# itself (neighbour distances E, cluster size and coverage, pose F) comes from the arena tracker
# over the UART: the message catalog of hal/lcn.dbc (TRACK, POSE, NEIGHBORS), one COBS frame per
# message (hal.framing; its receiver hal.framing_rx), kept by a hal.tracklink.TrackLink.
#
# Every place where one board differs from another is marked `# BOARD:`. The defaults are for a
# Raspberry Pi Pico (RP2040); the numbers, not the structure, change from board to board.
#
# Integers only, like the firmware (no floats, no `/`); imports only what MicroPython ships,
# hal and firmware. Not for CPython: `machine` exists only on boards (hosts only compile it).

import time

from machine import ADC, PWM, UART, Pin, unique_id

from firmware.hrsf_hardcoded import HrsfHardcoded as Controller  # EXPORT: controller
from firmware.params import Params
from hal.contract import OBSTACLE_LEFT, OBSTACLE_RIGHT, TICK_HZ
from hal.framing_rx import FrameDecoder
from hal.tracklink import TrackLink, xorshift16
from hal.palette import LED_OFF

# BOARD: where the Q-table lives (lcn export writes it there) and the most the store may hold.
QTABLE_FILE = "qtable.qt"
STORE_CAPACITY = 4096

# BOARD: this robot's id on the link (1..127): the tracker addresses its frames to it. Many boards
# may share one line (a radio dongle in broadcast mode, RS-485 multi-drop): each keeps only the
# frames with its own id (hal.tracklink), so give every robot its own. The board steps on its own
# clock: no SYNC, the plant's (node 0) or another robot's (0x080 + its id), moves it.
NODE_ID = 1
# BOARD: pins (RP2040 GPIO numbers; an STM32 board names them, e.g. "X1").
PIN_FLOOR_A = 26  # ADC0, centre floor sensor
PIN_FLOOR_B = 27  # ADC1, left (-45 deg)
PIN_FLOOR_C = 28  # ADC2, right (+45 deg)
PIN_BUMP_LEFT = 14  # contact switch at -45 deg, closes to ground
PIN_BUMP_RIGHT = 15  # contact switch at +45 deg, closes to ground
PIN_MOTOR_LEFT = 16  # PWM to the left H-bridge enable
PIN_DIR_LEFT = 17  # its direction input
PIN_MOTOR_RIGHT = 18
PIN_DIR_RIGHT = 19
PIN_LED = 25  # the Pico's on-board LED: on for any colour but off
# BOARD: the link: UART number, pins and baud rate.
UART_ID = 0
PIN_UART_TX = 0
PIN_UART_RX = 1
UART_BAUD = 115200
# BOARD: the drive train: half the wheel base (mm) and a wheel's speed at full duty (mm/s).
HALF_AXLE_MM = 40
WHEEL_MAX_MM_S = 200
PWM_HZ = 20000
# BOARD: 1 when a floor sensor reads high over dark floor (most reflective sensors do).
FLOOR_INVERTED = 0

PERIOD_US = 1000000 // TICK_HZ


class BoardHal:
    """The HAL contract on this board: local sensors and motors, the tracker's readings from `link`."""

    # Not a subclass of hal.base.Hal: its defaults (a sentence for each call a board lacks) would
    # take about 3 KB of heap. A board has every call but the radio's, which no controller calls
    # without require_radio() at boot, and that reads this flag.
    has_pose = True
    has_tracker = True
    has_radio = False

    def __init__(self, link):
        self.link = link
        # BOARD: ADC(Pin(n)) on rp2 and esp32 (on esp32 also .atten(ADC.ATTN_11DB)); ADC("X1") on stm32.
        self.adc_a = ADC(Pin(PIN_FLOOR_A))
        self.adc_b = ADC(Pin(PIN_FLOOR_B))
        self.adc_c = ADC(Pin(PIN_FLOOR_C))
        self.bump_left = Pin(PIN_BUMP_LEFT, Pin.IN, Pin.PULL_UP)
        self.bump_right = Pin(PIN_BUMP_RIGHT, Pin.IN, Pin.PULL_UP)
        self.pwm_left = PWM(Pin(PIN_MOTOR_LEFT), freq=PWM_HZ)
        self.pwm_right = PWM(Pin(PIN_MOTOR_RIGHT), freq=PWM_HZ)
        self.dir_left = Pin(PIN_DIR_LEFT, Pin.OUT)
        self.dir_right = Pin(PIN_DIR_RIGHT, Pin.OUT)
        self.led_pin = Pin(PIN_LED, Pin.OUT)
        self.uart = UART(UART_ID, baudrate=UART_BAUD, tx=Pin(PIN_UART_TX), rx=Pin(PIN_UART_RX))
        self.rx = bytearray(64)
        self.decoder = FrameDecoder()
        self.sink = link.feed  # bound once: poll() allocates no bound method
        self.tick = 0
        # BOARD: a seed of this robot's own; here folded from the chip's unique id.
        seed = 0
        for b in unique_id():
            seed = (seed * 31 + b) & 0xFFFF
        self.xs = seed or 1

    # -- the link ------------------------------------------------------------------------

    def poll(self):
        """Hand every byte the tracker sent since the last tick to the link; frames it holds."""
        n = self.uart.readinto(self.rx) if self.uart.any() else 0
        if n:
            self.decoder.feed(self.rx, n, self.sink)

    # -- sensors -------------------------------------------------------------------------

    def floor(self, buf3):
        # read_u16() is 0..65535 whatever the ADC's bits: the top 10 bits are the contract's 0..1023.
        a = self.adc_a.read_u16() >> 6
        b = self.adc_b.read_u16() >> 6
        c = self.adc_c.read_u16() >> 6
        if FLOOR_INVERTED:
            a = 1023 - a
            b = 1023 - b
            c = 1023 - c
        buf3[0] = a
        buf3[1] = b
        buf3[2] = c
        return 3

    def obstacle(self):
        bits = 0
        if not self.bump_left.value():  # BOARD: closed switch reads 0 with the pull-up
            bits |= OBSTACLE_LEFT
        if not self.bump_right.value():
            bits |= OBSTACLE_RIGHT
        return bits

    def neighbors(self, buf):
        return self.link.neighbors(buf)

    def cluster_size(self):
        return self.link.cluster_size()

    def cluster_coverage(self):
        return self.link.cluster_coverage()

    def pose(self, buf3):
        return self.link.pose(buf3)

    def ticks(self):
        return self.tick

    def rand(self):
        self.xs = xorshift16(self.xs)
        return self.xs

    # -- actuators -----------------------------------------------------------------------

    def drive(self, v, w):
        # Positive w turns right (clockwise): the left wheel runs faster.
        d = (w * HALF_AXLE_MM) // 1000
        self._wheel(self.pwm_left, self.dir_left, v + d)
        self._wheel(self.pwm_right, self.dir_right, v - d)

    def _wheel(self, pwm, direction, mm_s):
        # BOARD: open loop, duty proportional to speed; with wheel encoders close the loop here.
        if mm_s < 0:
            direction.value(1)
            mm_s = -mm_s
        else:
            direction.value(0)
        if mm_s > WHEEL_MAX_MM_S:
            mm_s = WHEEL_MAX_MM_S
        pwm.duty_u16(mm_s * 65535 // WHEEL_MAX_MM_S)

    def led(self, color):
        # BOARD: one plain LED here; an RGB LED or a NeoPixel shows tools/plot.py's LED_RGB[color].
        self.led_pin.value(0 if color == LED_OFF else 1)

    def stop(self):
        self.pwm_left.duty_u16(0)
        self.pwm_right.duty_u16(0)
        self.led_pin.value(0)

    # -- the store: the Q-table file in the board's flash file system ---------------------

    def store_read(self, buf):
        try:
            with open(QTABLE_FILE, "rb") as f:
                n = f.readinto(buf)
        except OSError:
            return 0  # no table yet: the learner starts from its default
        return n or 0

    def store_write(self, buf):
        if len(buf) > STORE_CAPACITY:
            raise ValueError("store_write: more than the store holds")
        with open(QTABLE_FILE, "wb") as f:
            f.write(buf)
        return len(buf)


def main():
    # The tracker's readings only (hal.tracklink): the board has its own motors, LED and store, and no
    # radio (hal.link.LinkHal, a bus node's HAL, adds those: 4.8 KB more heap for its code, 1.1 KB for
    # an instance against 464 B).
    link = TrackLink(NODE_ID, neighbor_capacity=32)
    hal = BoardHal(link)
    params = Params()
    # BOARD: your arena and swarm, as the simulator's scenario had them (firmware/params.py):
    # params.tr = 8; params.r_c_mm = 75; params.arena_w_mm = 900; params.arena_h_mm = 900
    ctrl = Controller(hal, params)
    step = ctrl.step
    poll = hal.poll
    due = time.ticks_us()
    try:
        while True:
            poll()
            step()
            hal.tick += 1
            due = time.ticks_add(due, PERIOD_US)
            wait = time.ticks_diff(due, time.ticks_us())
            if wait > 0:
                time.sleep_us(wait)
            else:
                due = time.ticks_us()  # a late tick: start the next period now, do not catch up
    finally:
        hal.stop()


if __name__ == "__main__":
    main()
