"""Reading logs: the reading half of :mod:`ifdt_cli.io` (docs/design.md, section 4), for code
that only reads (it imports no solver)."""

from ..io import (
                  SUFFIXES,
                  LogInfo,
                  LogReader,
                  LogStreams,
                  StreamInfo,
                  describe_log,
                  embedded_layout_text,
                  is_log,
                  open_log,
                  read_streams,
                  sidecar_layout_path,
)
from ..model import Stream

__all__ = ["SUFFIXES", "LogInfo", "LogReader", "LogStreams", "Stream", "StreamInfo", "describe_log",
           "embedded_layout_text", "is_log", "open_log", "read_streams", "sidecar_layout_path"]
