"""tools: the `lcn` command line. Importing simhost first chooses the firmware path
(simhost/firmware_path.py) before any tool imports firmware."""

import simhost  # noqa: F401
