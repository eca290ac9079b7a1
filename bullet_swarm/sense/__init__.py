"""Sensing, communication and faults: what each controller knows of itself and of the others
(a part of its own, between the world and the controllers; docs/method.md, "Sensing,
communication and faults").

config (the ``[sensing]``, ``[comms]``, ``[response]`` and ``[[faults]]`` sections), estimate
(own-state noise), messages (broadcast, latency, loss, range, extrapolation), faults (the
schedule), layer (all of it composed into one perception per tick). Off by default: a
scenario that leaves these sections out runs exactly as before.
"""

from bullet_swarm.sense.config import (FAULT_KINDS, CommsConfig, FaultEvent, ResponseConfig,
                                       SensingConfig)

__all__ = ["FAULT_KINDS", "CommsConfig", "FaultEvent", "ResponseConfig", "SensingConfig"]
