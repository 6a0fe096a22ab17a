"""Virtual Friend service: the ``vfriend`` command, the HTTP/WebSocket API and job management."""

__version__ = "0.1.0"
