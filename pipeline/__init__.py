"""tirepipe's orchestration layer: the command line, configuration and the execution of stages."""

__version__ = "0.1.0"
