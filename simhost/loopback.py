"""The addresses that only this machine can reach: `LOCAL_HOSTS`.

The local servers (`lcn can-hub`: simhost.socketcand; `lcn serial-pair`: simhost.null_modem)
have no authentication, so they listen on these names only.

Must not import tools.
"""

#: Hosts that only this machine can reach.
LOCAL_HOSTS = ("127.0.0.1", "localhost", "::1")
