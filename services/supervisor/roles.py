"""The supervisor's place in ``schemas/topology.toml``."""

from __future__ import annotations

from skyhold.schemas import keys

#: publishes its heartbeat, queries the bridge's command queryable, records ``skyhold/<unit>/**``
#: and may replay recordings under their original keys.
ROLE = keys.Role(
    service="supervisor",
    publishes=(keys.SUPERVISOR_HEARTBEAT,),
    queries=(keys.BRIDGE_COMMAND,),
    wildcards=("skyhold/<unit>/**",),
    replays=True,
)
