"""Suite-wide setup."""

import signal

# A runner that starts the suite in the background (nohup, `cmd &` in a script) hands it an
# ignored SIGINT, and exec passes that on to every child process. Tests that press Ctrl-C on a
# child khepera-hil need it to have Python's own SIGINT handling, so the suite takes it back;
# a handled (not ignored) signal reaches children as the default action.
if signal.getsignal(signal.SIGINT) == signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)
