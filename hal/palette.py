"""The LED palette: eight indices that every host shows the same way.

The paper colours robots by state (Figs. 2-8): red/green/purple/blue for the LRSF destination
quadrants Q1..Q4, yellow for stopped; red/green/yellow for HRSF forward/backward/stop; purple
for "speed up" in HRSF RL. Index 7 is reserved for hosts: a robot whose firmware raised is shown
in LED_FAULT, which no controller may set (SimHal refuses it).

RGB values (0xRRGGBB) are plain ints so that hosts and plots share one table.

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

#: Name of each index, for logs and legends.
LED_NAMES = ("off", "red", "green", "blue", "yellow", "purple", "cyan", "fault")

#: Display colour of each index, 0xRRGGBB.
LED_RGB = (0x404040, 0xE41A1C, 0x4DAF4A, 0x377EB8, 0xFFD92F, 0x984EA3, 0x17BECF, 0x000000)
