"""The LED palette: eight indices that every host shows the same way.

The paper colours robots by state (Figs. 2-8): red/green/purple/blue for the LRSF destination
quadrants Q1..Q4, yellow for stopped; red/green/yellow for HRSF forward/backward/stop; purple
for "speed up" in HRSF RL. Index 7 is reserved for hosts: a robot whose firmware raised is shown
in LED_FAULT, which no controller may set (SimHal refuses it).

How hosts show them (each index's name and 0xRRGGBB colour, `LED_NAMES`, `LED_RGB`) is
tools/plot.py's: a board loads this module, and on a board every name and constant here is RAM.

MicroPython-compatible: no imports.
"""

LED_OFF = 0
LED_RED = 1
LED_GREEN = 2
LED_BLUE = 3
LED_YELLOW = 4
LED_PURPLE = 5
LED_CYAN = 6
LED_FAULT = 7  # reserved for hosts: firmware fault

LED_COUNT = 8
