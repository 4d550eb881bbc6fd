"""Opening the CAN bus ``reinvbc control`` runs on, with a one-line error that says what to set up when it fails
(no SocketCAN in the kernel, no such device, an unknown python-can interface)."""

from __future__ import annotations

import errno

import can

#: the commands that create the Linux virtual CAN device ``{channel}`` (root needed)
VCAN_SETUP = ("sudo modprobe vcan && sudo ip link add dev {channel} type vcan && sudo ip link set up {channel}")


class BusError(ValueError):
    """The bus could not be opened (the message says why and what to do)."""


def open_bus(interface: str, channel: str) -> can.BusABC:
    """A python-can bus on ``interface``/``channel`` (own messages not received), or :class:`BusError`."""
    try:
        return can.Bus(interface=interface, channel=channel, receive_own_messages=False)
    except (OSError, can.CanError, ValueError, ImportError) as exc:
        why = str(exc).strip() or type(exc).__name__
        code = getattr(exc, "errno", None)
        if interface == "socketcan" and code in (errno.EAFNOSUPPORT, errno.ENODEV, errno.ENXIO):
            what = ("this kernel has no SocketCAN (CAN address family)" if code == errno.EAFNOSUPPORT
                    else f"no CAN device {channel!r}")
            raise BusError(f"cannot open socketcan channel {channel!r}: {what} ({why}); create a virtual CAN device "
                           f"with `{VCAN_SETUP.format(channel=channel)}`, or run without one: --interface virtual"
                           ) from None
        raise BusError(f"cannot open the {interface} bus on channel {channel!r}: {why} (python-can interfaces: "
                       "socketcan, virtual, pcan, kvaser, vector, ...; --interface virtual needs no hardware)"
                       ) from None
