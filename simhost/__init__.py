"""simhost: the hosts that implement the HAL. Importing it chooses the firmware path first
(interpreted or compiled: simhost/firmware_path.py), before any module here imports firmware."""

from simhost.firmware_path import select as _select

_select()
