"""Process exit codes, from sysexits(3), so systemd and scripts can tell bad input from bugs."""

EX_OK = 0
EX_USAGE = 64  # a command-line value is malformed (argparse errors too)
EX_DATAERR = 65  # an input file is malformed (not a RAMS recording, bad labels, bad records)
EX_NOINPUT = 66  # an input file does not exist or cannot be read
EX_UNAVAILABLE = 69  # an optional part is not installed (matplotlib for --plots), a Dask scheduler does not answer
EX_SOFTWARE = 70  # an internal error
EX_CANTCREAT = 73  # an output file or directory cannot be created
EX_IOERR = 74  # a file could not be read or written
EX_TEMPFAIL = 75  # try again later (a live writer holds the directory; the device is busy)
EX_CONFIG = 78  # the configuration is invalid

# Not sysexits, but conventions that other tools read:
EX_NOT_RUNNING = 3  # `rams status`: the daemon is not running (the LSB status code systemctl uses)
EX_INTERRUPTED = 130  # stopped by Ctrl-C (128 + SIGINT, as a shell reports it)
EX_BROKEN_PIPE = 141  # stdout was closed by its reader (`| head`): 128 + SIGPIPE, what a shell reports for cat
