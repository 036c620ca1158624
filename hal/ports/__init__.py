"""hal.ports: what runs on a robot's own board, beside (or instead of) the firmware.

- `hal.ports.remote`: the reference I/O loop of a robot whose brain is a laptop (`lcn bridge`):
  it streams its sensors as catalog frames, obeys DRIVE, and stops by itself when no DRIVE comes
  (`Board` is the part a board port implements). Its `FollowLoop` is a physical robot of a mixed
  run (`lcn run --physical`): it takes its node's DRIVE off the bus to its motors, sends nothing.

MicroPython-compatible: modules here import only hal (and, in a board's own port file, `machine`).
"""
