"""Transitional: the names of agent.keys, agent.cells and agent.messages (removed once moved)."""
from agent.cells import Cell, cell_of, cells_for_disk, cells_of, neighbourhood  # noqa: F401
from agent.errors import WireError  # noqa: F401
from agent.keys import PREFIX, Keys, check_name, fetch_parameters, parse_fetch_parameters  # noqa: F401
from agent.messages import (  # noqa: F401
    INTRUDER_ID, MESSAGES, SCHEMA_VERSION, Clock, Command, DropCounter, Event, GsTelemetry,
    Message, Param, PoseCell, Status, decode, describe_schemas, encode, now_ns)
