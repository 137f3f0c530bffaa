"""How long connecting to a Dask scheduler may take (``--scheduler-timeout``), apart from the connection itself.

The command line's parser gives these in every command's help; here they
cost it no import of the sockets and threads :mod:`gcal.planning.scheduler`
connects with.
"""
DEFAULT_TIMEOUT = 30.0        # seconds: --scheduler-timeout
MAX_TIMEOUT = 86_400.0
