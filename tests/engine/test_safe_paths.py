"""The one resolver of user-given names and paths: nothing outside its folder, one sentence each."""
import os

import pytest

from engine.core.errors import UserError
from engine.core.safe_paths import check_folder_name, check_writable_folder, regular_file, resolve_inside


@pytest.fixture
def tree(tmp_path):
    root = tmp_path / "models"
    (root / "a").mkdir(parents=True)
    (tmp_path / "outside").mkdir()
    (root / "escape").symlink_to(tmp_path / "outside")
    return tmp_path, root


def test_names_inside_resolve(tree):
    _, root = tree
    assert resolve_inside(root, "a") == (root / "a").resolve()
    assert resolve_inside(root, "a/new.json") == (root / "a" / "new.json").resolve()
    assert resolve_inside(root, root / "a") == (root / "a").resolve()


@pytest.mark.parametrize("name", ["../outside", "a/../../outside", "/etc", "escape", "escape/x", ".", "", "  ", "a\x00b"])
def test_names_that_leave_the_folder_are_refused(tree, name):
    _, root = tree
    with pytest.raises(UserError) as caught:
        resolve_inside(root, name, "model")
    message = str(caught.value)
    assert message.endswith(".") and "\n" not in message


def test_refusal_does_not_tell_whether_the_path_exists(tree):
    tmp, root = tree
    with pytest.raises(UserError) as there:
        resolve_inside(root, "../outside", "model")
    with pytest.raises(UserError) as absent:
        resolve_inside(root, "../nowhere", "model")
    assert str(there.value).replace("'../outside'", "X") == str(absent.value).replace("'../nowhere'", "X")


@pytest.mark.parametrize("name", ["a/b", "..", ".", "x" * 121, "tab\there", "c:d", ""])
def test_folder_names(name):
    with pytest.raises(UserError):
        check_folder_name(name)


def test_plain_folder_name_passes():
    assert check_folder_name("My voice 2") == "My voice 2"


def test_a_name_with_a_newline_is_refused_without_being_quoted():
    with pytest.raises(UserError) as refused:
        check_folder_name("a/b\nc")
    assert "\n" not in str(refused.value) and "control characters" in str(refused.value)


def test_a_folder_to_write_may_be_new_but_not_under_a_file(tmp_path):
    (tmp_path / "a-file").write_text("x")
    assert check_writable_folder(tmp_path / "new" / "deeper", "output folder") == tmp_path / "new" / "deeper"
    assert check_writable_folder(tmp_path, "output folder") == tmp_path
    for bad, words in ((tmp_path / "a-file", "not a writable folder"), (tmp_path / "a-file" / "sub", "not a writable folder"),
                       ("", "is empty"), (f"{tmp_path}/a\x00b", "NUL")):
        with pytest.raises(UserError, match=words):
            check_writable_folder(bad, "output folder")
    assert not (tmp_path / "new").exists(), "checking makes nothing"


def test_regular_file_says_what_the_path_really_is(tmp_path):
    fifo = tmp_path / "pipe.wav"
    os.mkfifo(fifo)
    loop = tmp_path / "loop.wav"
    loop.symlink_to(loop)
    dangling = tmp_path / "dangling.wav"
    dangling.symlink_to(tmp_path / "gone.wav")
    big = tmp_path / "big.wav"
    big.write_bytes(b"x" * 4096)
    cases = {fifo: "named pipe", loop: "points back to itself", dangling: "does not exist",
             tmp_path: "folder", tmp_path / "none.wav": "does not exist"}
    if os.path.exists("/dev/zero"):
        cases[type(tmp_path)("/dev/zero")] = "device"
    for path, words in cases.items():
        with pytest.raises(UserError, match=words):
            regular_file(path, "audio file")
    with pytest.raises(UserError, match="the most this reads"):
        regular_file(big, "audio file", max_bytes=1024)
    assert regular_file(big, "audio file") == big
