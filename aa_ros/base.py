"""What every AnnotateAnything node shares: declared parameters, core logs on /rosout, error answers."""
from __future__ import annotations

import logging
import os
import pathlib
import socket
import traceback

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node

from aa_core.embodiment import CONFIG_DIR, EmbodimentFile, load_embodiment
from aa_core.errors import AnnotateError
from aa_ros import params

# The loggers of the pure core whose records a node forwards to /rosout.
CORE_LOGGERS = ("aa_core",)


class RosoutHandler(logging.Handler):
    """Forwards stdlib ``logging`` records to an rclpy logger (and so to /rosout).

    The core logs with the standard library, which rclpy does not see; without
    this, core warnings (a skipped degenerate piece, a hull repair) reach
    neither the console nor a bag of /rosout.
    """

    def __init__(self, node: Node):
        super().__init__()
        self._logger = node.get_logger()

    def emit(self, record: logging.LogRecord) -> None:
        try:
            text = f"[{record.name}] {record.getMessage()}"
            if record.exc_info:
                text += "\n" + "".join(traceback.format_exception(*record.exc_info))
        except Exception:  # a malformed record must not take the node down (logging's own rule)
            self.handleError(record)
            return
        level = record.levelno
        if level >= logging.ERROR:
            self._logger.error(text)
        elif level >= logging.WARNING:
            self._logger.warning(text)
        elif level >= logging.INFO:
            self._logger.info(text)
        else:
            self._logger.debug(text)


class AANode(Node):
    """An rclpy node whose core loggers (``aa_core`` and the node's own name) go to /rosout."""

    def __init__(self, name: str, **kwargs):
        super().__init__(name, **kwargs)
        self._rosout = RosoutHandler(self)
        for logger_name in CORE_LOGGERS + (name,):
            logger = logging.getLogger(logger_name)
            logger.addHandler(self._rosout)
            if logger.level == logging.NOTSET:
                logger.setLevel(logging.INFO)
            # the record is on /rosout now; the root logger's stderr would print it twice
            logger.propagate = False

    def param(self, name: str, default, description: str):
        """Declare parameter ``name`` with ``default`` and ``description``; its value."""
        return self.declare_parameter(name, default, ParameterDescriptor(description=description)).value

    def worker_id_parameter(self) -> str:
        """``worker_id``: this worker's name in its pool, unique on the ROS domain (host and pid by default)."""
        default_id = f"{socket.gethostname().replace('-', '_')}_{os.getpid()}"
        return self.param("worker_id", default_id, "unique name of this worker in the pool")

    def config_dir_parameter(self) -> pathlib.Path:
        """``config_dir``: the folder holding ``embodiments/<name>.yaml``; declares their values too.

        Each value of each embodiment file is the read-only parameter ``embodiments.<name>.<path>``
        (:func:`aa_ros.params.embodiment_overrides`); :meth:`embodiment` applies what was set.
        """
        config_dir = pathlib.Path(self.param("config_dir", str(CONFIG_DIR), "folder holding embodiments/<name>.yaml"))
        self._config_dir = config_dir
        self.embodiment_overrides = params.embodiment_overrides(self, config_dir)
        return config_dir

    def embodiment(self, name: str) -> EmbodimentFile:
        """Embodiment ``name`` from ``config_dir`` with this node's ``embodiments.<name>.*`` values."""
        return load_embodiment(name, self._config_dir, self.embodiment_overrides.get(name))

    def fail(self, result, exc: BaseException):
        """Set ``result.success = false`` and a message for ``exc``; returns ``result``.

        An :class:`~aa_core.errors.AnnotateError` is bad input and its text
        goes to the client as is; anything else is a bug, logged with its
        traceback, and the client still gets an answer.
        """
        if isinstance(exc, AnnotateError):
            result.success, result.message = False, str(exc)
        else:
            self.get_logger().error(f"internal error: {traceback.format_exc()}")
            result.success, result.message = False, f"internal error: {type(exc).__name__}: {exc}"
        return result

    def destroy_node(self):
        for logger_name in CORE_LOGGERS + (self.get_name(),):
            logging.getLogger(logger_name).removeHandler(self._rosout)
        super().destroy_node()
