"""The firmware path (interpreted or compiled: simhost/firmware_path.py) is chosen before any
test module imports firmware, as in every host."""

import simhost  # noqa: F401
