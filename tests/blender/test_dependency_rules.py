"""The dependency installer's pure rules: which requirement strings and package indexes pass, the
fixed pip command they become, and the environment pip runs in.

Runs in-process with the bpy module (app/dependencies.py imports bpy); nothing here starts pip or
installs anything: test_security_deps_blender.py drives the installed extension.
"""
import os
import re
import sys

import pytest

pytest.importorskip("bpy")

pytestmark = pytest.mark.blender

from in_process import REPO_ROOT  # noqa: E402,F401  (the repository root as the package `threediface`)

from threediface.app import dependencies  # noqa: E402
from threediface.engine.core.errors import UserError  # noqa: E402


def assert_one_sentence(message: str) -> None:
    assert message and "\n" not in message and "Traceback" not in message, message
    assert message.endswith(".") and not re.search(r"[.!?] +[A-Z]", message), message


GOOD_REQUIREMENTS = ("torch", "torch==2.13.0", "soxr==0.5.0.post1", "transformers[torch]>=4.40,<5",
                     "zope.interface~=6.0", "Foo_Bar-baz!=1.*", "numpy>=1.26.4", "pkg[a,b]", "x==1.0+cpu")

BAD_REQUIREMENTS = (
    "--help", "--target", "-e", "--find-links=http://127.0.0.1:9/", "-rrequirements.txt",
    "http://127.0.0.1:9/evil-1.0.tar.gz", "git+https://example.org/evil.git", "evil@https://example.org/e.whl",
    "./evil", "/tmp/evil", "..", "C:\\evil", "~/evil", "evil-1.0.tar.gz", "evil-1.0-py3-none-any.whl",
    "evil.zip", "torch;python_version>'3'", "torch==", "torch>=", "torch===2.0", "torch[", "torch[cuda",
    "_torch", "torch-", "to rch", "", "torch==2.0;", "torch (==2.0)", "torch==2.0\n--help",
)


@pytest.mark.parametrize("requirement", GOOD_REQUIREMENTS)
def test_plain_requirements_pass_unchanged(requirement):
    assert dependencies.validated_requirement(requirement) == requirement


@pytest.mark.parametrize("requirement", BAD_REQUIREMENTS)
def test_options_paths_links_and_markers_are_refused_naming_the_entry(requirement):
    with pytest.raises(UserError) as refusal:
        dependencies.validated_requirement(requirement)
    message = str(refusal.value)
    assert_one_sentence(message)
    assert message.startswith(repr(requirement)) and "not a package requirement" in message


def test_the_first_bad_entry_of_a_list_is_named():
    with pytest.raises(UserError) as refusal:
        dependencies.validated_requirements(["soxr", "--target", "/elsewhere", "--help"])
    assert str(refusal.value).startswith("'--target' is not a package requirement")
    with pytest.raises(UserError, match="No packages were named"):
        dependencies.validated_requirements([])


def test_a_long_entry_is_shortened_in_the_sentence():
    with pytest.raises(UserError) as refusal:
        dependencies.validated_requirement("--" + "x" * 500)
    assert_one_sentence(str(refusal.value))
    assert len(str(refusal.value)) < 200


@pytest.mark.parametrize("url", ["https://download.pytorch.org/whl/cpu", "https://pypi.org/simple",
                                 "https://mirror.example:8443/pypi/simple/"])
def test_https_package_indexes_pass(url):
    assert dependencies.validated_index_url(url) == url


@pytest.mark.parametrize("url", ["http://127.0.0.1:9/simple", "file:///tmp/wheels", "ftp://example.org/simple",
                                 "--index-url", "https://", "https:///simple", "https://ex ample.org/simple",
                                 "https://example.org/simple\n--help", "https://[::1/simple", "https://host:0/",
                                 "https://host:99999/", "download.pytorch.org/whl/cpu", ""])
def test_other_package_indexes_are_refused(url):
    with pytest.raises(UserError) as refusal:
        dependencies.validated_index_url(url)
    assert_one_sentence(str(refusal.value))
    assert str(refusal.value).startswith("The Package Index must be an https:// address")


FIXED_PREFIX = [sys.executable, "-I", "-m", "pip", "install", "--isolated", "--no-input",
                "--disable-pip-version-check", "--only-binary=:all:", "--no-cache-dir", "--upgrade"]


def test_a_local_wheel_folder_never_reaches_an_index():
    command = dependencies.pip_install_command(["soxr==0.5.0.post1", "torch"], "/ext/site-packages",
                                               wheel_dir="/wheels", index_url="https://example.org/simple",
                                               constraints_file="/ext/constraints.txt")
    assert command == FIXED_PREFIX + ["--target", "/ext/site-packages", "--constraint", "/ext/constraints.txt",
                                      "--no-index", "--find-links", "/wheels", "--", "soxr==0.5.0.post1", "torch"]


def test_online_installs_name_their_index_and_default_to_pypi():
    command = dependencies.pip_install_command(["torch"], "/t", index_url="https://download.pytorch.org/whl/cpu")
    assert command == FIXED_PREFIX + ["--target", "/t", "--index-url", "https://download.pytorch.org/whl/cpu",
                                      "--", "torch"]
    default = dependencies.pip_install_command(["torch"], "/t")
    assert default[default.index("--index-url") + 1] == "https://pypi.org/simple"
    assert "--no-index" not in default and "--find-links" not in default


@pytest.mark.parametrize("requirements, index_url", [(["--target", "/elsewhere"], ""), (["torch"], "http://x.org/")])
def test_the_command_builder_checks_what_it_is_given(requirements, index_url):
    with pytest.raises(UserError):
        dependencies.pip_install_command(requirements, "/t", index_url=index_url)


def test_pip_runs_without_the_callers_pip_and_python_variables_and_programs():
    caller = {"PATH": "/usr/bin", "Path": "/evil", "HOME": "/home/a", "HTTPS_PROXY": "http://proxy:3128",
              "TMPDIR": "/tmp/a", "PIP_TARGET": "/elsewhere", "PIP_FIND_LINKS": "http://evil/", "pip_index_url": "http://evil/",
              "PIP_CONFIG_FILE": "/home/a/evil.conf", "PYTHONPATH": "/evil", "PYTHONSTARTUP": "/evil.py",
              "PYTHONHOME": "/evil", "PythonUserBase": "/evil"}
    environment = dependencies.pip_environment(caller)
    assert environment == {"HOME": "/home/a", "HTTPS_PROXY": "http://proxy:3128", "TMPDIR": "/tmp/a",
                           "PIP_CONFIG_FILE": os.devnull, "PATH": os.path.dirname(sys.executable)}


def test_files_of_the_wheel_folder_that_are_not_wheels_are_listed(tmp_path):
    for name in ("soxr-0.5.0-py3-none-any.whl", "evil-1.0.tar.gz", "evil-2.0.zip", "README.txt", "odd.WHL",
                 "two\nlines.tar.gz"):
        (tmp_path / name).write_bytes(b"x")
    (tmp_path / "sub.whl").mkdir()  # a folder pip does not look into
    skipped = dependencies.files_pip_skips(str(tmp_path))
    assert skipped == ["'two\\nlines.tar.gz'", "README.txt", "evil-1.0.tar.gz", "evil-2.0.zip", "odd.WHL"]
    clause = dependencies.skipped_files_clause(skipped[2:4])
    assert clause == "the Local Wheel Folder's evil-1.0.tar.gz and evil-2.0.zip are not wheels, skipped and never built"
    many = dependencies.skipped_files_clause([f"f{i}.tar.gz" for i in range(8)])
    assert many.endswith("f3.tar.gz, f4.tar.gz and 3 more are not wheels, skipped and never built")
    single = dependencies.skipped_files_clause(["evil-1.0.tar.gz"])
    assert single == "the Local Wheel Folder's evil-1.0.tar.gz is not a wheel, skipped and never built"
    assert dependencies.skipped_files_clause([]) == ""
