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


def test_unwritable_folders_have_one_message_form(tmp_path):
    # The output's and the cache's: "cannot write [WHAT ]to FOLDER: DETAIL (REASON)", the
    # reason in the operating system's words, never "[Errno N] …".
    blocker = tmp_path / "a file"
    blocker.write_text("x")
    with pytest.raises(StarbowError) as out:
        sb.check_output(str(blocker / "sub" / "o.png"))
    with pytest.raises(StarbowError) as cache:
        sb.check_writable_folder(str(blocker / "sub"), "the radiance-map cache")
    assert str(out.value) == f"cannot write to {blocker}/sub: {blocker} is not a folder"
    assert str(cache.value) == (f"cannot write the radiance-map cache to {blocker}/sub: "
                                f"{blocker} is not a folder")
    with pytest.raises(StarbowError) as proc:  # refuses new files whoever asks, root too
        sb.check_writable_folder("/proc/starbow_cache/x", "the radiance-map cache")
    text = str(proc.value)
    assert text.startswith("cannot write the radiance-map cache to /proc/starbow_cache/x: "
                           "/proc does not accept new files (") and text.endswith(")"), text
    assert "Errno" not in text and "'/proc" not in text, text
    assert not (tmp_path / "a file").is_dir()  # nothing was created


def test_exposures_beyond_32_bit_floats_and_eevee_direct_are_refused():
    assert sb.FrameSettings(exposure=-126).exposure == -126.0
    assert sb.FrameSettings(exposure="127").exposure == 127.0
    for bad in (128, -127, 1e308, float("inf")):
        with pytest.raises(StarbowError, match="stops"):
            sb.FrameSettings(exposure=bad)
    with pytest.raises(StarbowError, match="needs Cycles, not --engine eevee"):
        sb.FrameSettings(method="direct", engine="eevee")
    assert sb.FrameSettings(method="direct", engine="cycles").engine == "cycles"
