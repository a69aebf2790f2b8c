"""Exit codes of every ``flightsamp`` command (README "Exit codes"): one definition for the whole CLI."""

#: the command did what was asked
EXIT_OK = 0
#: no result: planning found no path, a flight was not flown or was stopped, a validation fell short, an interrupt
EXIT_NO_RESULT = 1
#: bad input: one line on stderr naming the option or file, no traceback
EXIT_BAD_INPUT = 2

__all__ = ["EXIT_BAD_INPUT", "EXIT_NO_RESULT", "EXIT_OK"]
