"""Exit statuses of the ``facadex`` command (written down in docs/cli.md).

=====  ==========================================================================
code   meaning
=====  ==========================================================================
0      success
1      finished, with a negative result: some buildings failed (``reconstruct``,
       every output still written), the file is invalid (``validate``)
2      usage error: an unknown option, a bad option value, a file named on the
       command line that does not exist, an output folder that does not exist
3      bad input data: an input that cannot be read or used as given (a city model
       that is not CityJSON, a panorama table with bad cells, an unreadable or
       absurdly large image, a detector model that does not load)
4      an output cannot be written (permissions, a full disk)
70     internal error: a bug in facadex (the traceback is printed; please report it)
130    interrupted (Ctrl-C): what was finished is kept; the same command resumes
=====  ==========================================================================
"""

from __future__ import annotations

from facadex.errors import FacadexError, OutputError

OK = 0
NEGATIVE_RESULT = 1
USAGE = 2  # click's own status for usage errors
BAD_INPUT = 3
OUTPUT_FAILED = 4
INTERNAL_ERROR = 70  # EX_SOFTWARE of sysexits.h
INTERRUPTED = 130  # 128 + SIGINT, as shells report it


def exit_code_for(error: FacadexError) -> int:
    """The exit status for an error the library raised on purpose.

    >>> from facadex.errors import CityModelError
    >>> exit_code_for(CityModelError("x")), exit_code_for(OutputError("y"))
    (3, 4)
    """
    return OUTPUT_FAILED if isinstance(error, OutputError) else BAD_INPUT
