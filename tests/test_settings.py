"""The frame settings' checks (addon/core/settings.py), each on its own (pure).

The command line exercises them end to end: ``tests/test_cli.py`` (each bad option: one line,
exit 2, no file) and ``tests/test_farm_grade.py`` (a fuzz test over the command line, and the
frame files: placeholders, claims, temporaries).
"""

import pytest

from starbow.addon.core import settings as sb
from starbow.addon.core.errors import StarbowError
from starbow.addon.core.settings import check_method


def test_check_method_accepts_direct_and_still_refuses_unknown_methods():
    check_method("direct", "full")
    with pytest.raises(StarbowError, match="unknown method"):
        check_method("osl", "full")


def test_command_line_accepts_adaptive():
    from starbow.addon.core import settings

    settings.check_method("cubemap", "adaptive")  # no longer refused
    with pytest.raises(settings.StarbowError):
        settings.check_method("cubemap", "partial")


def test_settings_refuse_directly():
    with pytest.raises(StarbowError, match="longer than"):
        sb.check_output("/tmp/" + "y" * 256 + ".png")
