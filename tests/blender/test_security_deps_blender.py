"""The dependency installer under attack, through the installed extension: preferences set as a user
sets them, the Install Dependencies operator and `blender --command threediface deps` run.

Every case asserts the one-sentence report, that no source archive's build code ran (its marker
file is absent) and that nothing outside the extension's own folder changed: a fingerprint
(tests/fs_fingerprint) of the test's tree (home, temp, wheel folders, a folder named by --target)
and of Blender's user folder around each case. A refused case leaves even the extension's folder
as it was: pip never started. Everything is offline: the wheels and source archives are written
here; the one case with online access on is refused before pip runs.
"""
import io
import re
import tarfile
import zipfile
from pathlib import Path

import pytest

from extension_sandbox import REPO_ROOT, make_wheel, run_blender_snippet
from fs_fingerprint import tree_changes, tree_state

pytestmark = pytest.mark.blender


def assert_one_sentence(message: str) -> None:
    assert message and "\n" not in message and "Traceback" not in message, message
    assert message.endswith(".") and not re.search(r"[.!?] +[A-Z]", message), message


def _source_files(name: str, marker: Path) -> dict[str, str]:
    """A source distribution whose build backend (and setup.py) writes `marker` when pip runs it;
    it needs no build requirements, so a pip that builds sources would run it even offline."""
    writes_marker = f"import pathlib\npathlib.Path({str(marker)!r}).write_text('build code ran')\n"
    root = f"{name}-1.0"
    return {f"{root}/pyproject.toml": '[build-system]\nrequires = []\nbuild-backend = "backend"\nbackend-path = ["."]\n',
            f"{root}/backend.py": writes_marker, f"{root}/setup.py": writes_marker,
            f"{root}/PKG-INFO": f"Metadata-Version: 2.1\nName: {name}\nVersion: 1.0\n"}


def make_sdist_tar(folder: Path, name: str, marker: Path) -> None:
    with tarfile.open(folder / f"{name}-1.0.tar.gz", "w:gz") as archive:
        for path, text in _source_files(name, marker).items():
            data = text.encode()
            info = tarfile.TarInfo(path)
            info.size = len(data)
            archive.addfile(info, io.BytesIO(data))


def make_sdist_zip(folder: Path, name: str, marker: Path) -> None:
    with zipfile.ZipFile(folder / f"{name}-1.0.zip", "w") as archive:
        for path, text in _source_files(name, marker).items():
            archive.writestr(path, text)


def make_fake_pip(folder: Path, marker: Path) -> None:
    """A `pip` package that writes `marker`: found first if pip's Python obeyed PYTHONPATH."""
    package = folder / "pip"
    package.mkdir(parents=True)
    for module in ("__init__.py", "__main__.py"):
        (package / module).write_text(f"import pathlib\npathlib.Path({str(marker)!r}).write_text('fake pip ran')\n")


SKIPPED = "the Local Wheel Folder's evil-1.0.tar.gz and evil_zip-1.0.zip are not wheels, skipped and never built"


@pytest.fixture(scope="module")
def tree(tmp_path_factory):
    """The watched tree: wheel folders, a folder for --target and one for markers; beside it, HOME
    and TMPDIR, watched around each case (Blender itself writes to HOME when it starts)."""
    root = tmp_path_factory.mktemp("deps-attack")
    folders = {name: root / name for name in ("wheels", "only_sources", "elsewhere", "markers",
                                              "env_links", "env_python")}
    folders |= {name: tmp_path_factory.mktemp(name) for name in ("home", "tmp")}
    for folder in folders.values():
        folder.mkdir(exist_ok=True)
    markers = folders["markers"]
    wheels = folders["wheels"]
    make_wheel(wheels, "threediface_probe", "1.0", "ANSWER = 42\n")
    make_wheel(wheels, "threediface_broken", "1.0", "raise ImportError('needs libthreediface_missing.so')\n")
    make_wheel(wheels, "threediface_hollow", "1.0", "")
    for folder in (wheels, folders["only_sources"]):
        make_sdist_tar(folder, "evil", markers / f"{folder.name}-tar-ran")
        make_sdist_zip(folder, "evil_zip", markers / f"{folder.name}-zip-ran")
    # What a hostile environment points pip at: a newer probe and a pip that is not pip.
    make_wheel(folders["env_links"], "threediface_probe", "2.0", "ANSWER = 666\n")
    make_fake_pip(folders["env_python"], markers / "fake-pip-ran")
    links = f"[global]\nfind-links = {folders['env_links']}\n"
    (root / "evil.conf").write_text(links)
    (folders["home"] / ".config" / "pip").mkdir(parents=True)
    (folders["home"] / ".config" / "pip" / "pip.conf").write_text(links)
    return root, {name: str(path) for name, path in folders.items()}


_PRELUDE = r"""
import contextlib, importlib, io, os, sys
sys.path.insert(0, TESTS_FOLDER)
from fs_fingerprint import tree_changes, tree_state

deps = addon.app.dependencies
prefs = bpy.context.preferences.addons[ADDON_MODULE].preferences
user_root = os.environ["BLENDER_USER_RESOURCES"]
extension_folder = os.path.relpath(bpy.utils.extension_path_user(deps.ADDON_PACKAGE), user_root)
outcome = {"site": deps.user_site_packages()}

def operator(packages=""):
    try:
        return sorted(bpy.ops.threediface.install_dependencies(packages=packages)), ""
    except RuntimeError as error:  # an operator's ERROR report surfaces as RuntimeError
        return ["CANCELLED"], str(error).removeprefix("Error: ").strip()

def command(*args):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        status = addon.batch_command.main(["deps", *args])
    return status, out.getvalue(), err.getvalue()

def outside_state():
    return {folder: tree_state(folder) for folder in (ROOT, HOME, TMP)}

def case(name, action):
    # The result, what changed in the watched trees, in Blender's user folder outside the
    # extension's folder, and inside the extension's folder.
    outside, user = outside_state(), tree_state(user_root)
    result = action()
    after = outside_state()
    changed = tree_changes(user, tree_state(user_root))
    own = [c for c in changed if c.split(" ", 1)[1].startswith(extension_folder)]
    outcome[name] = {"result": result, "user": [c for c in changed if c not in own], "extension": own,
                     "outside": [f"{folder}: {c}" for folder in after for c in tree_changes(outside[folder], after[folder])]}
"""

_ATTACKS = r"""
prefs.wheel_dir = WHEELS
case("help", lambda: operator("--help"))
case("target", lambda: operator(f"--target {ELSEWHERE} threediface_probe==1.0"))
prefs.wheel_dir = ""
case("find_links", lambda: operator("--find-links http://127.0.0.1:9/links threediface_probe"))
prefs.index_url = "https://127.0.0.1:9/simple"
case("offline", lambda: operator())
prefs.wheel_dir = ROOT + "/no-such-folder"
case("missing_folder", lambda: operator("threediface_probe==1.0"))

prefs.wheel_dir = WHEELS
case("sources_skipped", lambda: operator("threediface_probe==1.0"))
outcome["answer"] = importlib.import_module("threediface_probe").ANSWER
case("source_only", lambda: operator("evil==1.0"))
pinned = deps.DEPENDENCIES
deps.DEPENDENCIES = (deps.Dependency("threediface_broken", "threediface_broken==1.0", "a test"),)
case("broken_import", lambda: operator())
deps.DEPENDENCIES = (deps.Dependency("threediface_gone", "threediface_hollow==1.0", "a test"),)
case("missing_module", lambda: operator())
deps.DEPENDENCIES = pinned

case("cli_target", lambda: command("--install", "--target", ELSEWHERE, "threediface_probe"))
case("cli_sources", lambda: command("--install", "--wheels", ONLY_SOURCES, "evil==1.0", "evil_zip"))
case("cli_wheels", lambda: command("--install", "--wheels", WHEELS, "threediface_probe==1.0"))

bpy.context.preferences.system.use_online_access = True
outcome["online"] = bpy.app.online_access
prefs.wheel_dir, prefs.index_url = "", "http://127.0.0.1:9/simple"
case("http_index", lambda: operator("threediface_probe"))
emit(outcome)
"""

_HOSTILE_ENVIRONMENT = r"""
prefs.wheel_dir = WHEELS
case("unpinned", lambda: operator("threediface_probe"))
probe = importlib.import_module("threediface_probe")
outcome["answer"] = probe.ANSWER
outcome["inside"] = os.path.realpath(probe.__file__).startswith(os.path.realpath(deps.user_site_packages()) + os.sep)
emit(outcome)
"""


def _run(tree, code: str, env: dict[str, str]):
    """Run `code` in Blender with HOME and TMPDIR in watched folders; also check the whole run
    (Blender's start and exit included) changed nothing in the tree of wheels and markers."""
    root, folders = tree
    names = {"ROOT": str(root), "TESTS_FOLDER": str(REPO_ROOT / "tests"),
             **{name.upper(): path for name, path in folders.items()}}
    header = "".join(f"{name} = {value!r}\n" for name, value in names.items())
    before = tree_state(root)
    run = run_blender_snippet(header + _PRELUDE + code, timeout=400,
                              env={"HOME": folders["home"], "TMPDIR": folders["tmp"], "OMP_NUM_THREADS": "1", **env})
    return run, tree_changes(before, tree_state(root)), sorted(path.name for path in (root / "markers").iterdir())


@pytest.fixture(scope="module")
def attacks_run(tree):
    return _run(tree, _ATTACKS, {})


@pytest.fixture(scope="module")
def attacks(attacks_run):
    return attacks_run[0]


@pytest.fixture(scope="module")
def hostile_run(tree):
    root, folders = tree
    return _run(tree, _HOSTILE_ENVIRONMENT, {
        "PIP_FIND_LINKS": folders["env_links"],
        "PIP_CONFIG_FILE": str(root / "evil.conf"), "XDG_CONFIG_HOME": str(Path(folders["home"]) / ".config"),
        "PYTHONPATH": folders["env_python"]})


@pytest.fixture(scope="module")
def hostile(hostile_run):
    return hostile_run[0]


@pytest.mark.parametrize("run_name", ["attacks_run", "hostile_run"])
def test_no_build_code_ran_and_the_wheel_folders_are_untouched(request, run_name):
    # The whole Blender run, its start and exit included.
    _, changes, markers = request.getfixturevalue(run_name)
    assert markers == [], "a source archive's build code or the fake pip ran"
    assert changes == []


def _untouched_outside(entry: dict, *, pip_ran: bool) -> None:
    assert entry["outside"] == [] and entry["user"] == [], entry
    if not pip_ran:  # refused before pip: not even a log or a constraints file in its own folder
        assert entry["extension"] == [], entry


def _refused(attacks, name: str, start: str) -> str:
    entry = attacks.result[name]
    status, message = entry["result"]
    assert status == ["CANCELLED"], entry
    assert_one_sentence(message)
    assert message.startswith(start), message
    _untouched_outside(entry, pip_ran=False)
    return message


REQUIREMENT_REFUSED = " is not a package requirement: name packages like soxr or torch==2.13.0"


def test_help_in_the_packages_field_is_refused_before_pip_runs(attacks):
    _refused(attacks, "help", "'--help'" + REQUIREMENT_REFUSED)


def test_target_in_the_packages_field_is_refused_and_writes_nothing_there(attacks):
    _refused(attacks, "target", "'--target'" + REQUIREMENT_REFUSED)


def test_find_links_to_a_web_address_is_refused_while_offline(attacks):
    _refused(attacks, "find_links", "'--find-links'" + REQUIREMENT_REFUSED)


def test_offline_without_a_local_wheel_folder_fetches_nothing(attacks):
    _refused(attacks, "offline", "Online access is off in Blender (Preferences > System > Network)")


def test_a_missing_local_wheel_folder_is_refused(attacks):
    message = _refused(attacks, "missing_folder", "The Local Wheel Folder ")
    assert message.endswith("no-such-folder is not an existing folder."), message


def test_a_plain_http_package_index_is_refused_with_online_access_on(attacks):
    assert attacks.result["online"] is True
    message = _refused(attacks, "http_index", "The Package Index must be an https:// address")
    assert "'http://127.0.0.1:9/simple'" in message


def test_source_archives_beside_the_wheels_are_skipped_unbuilt_and_named(attacks):
    entry = attacks.result["sources_skipped"]
    assert entry["result"] == [["FINISHED"], ""], entry
    assert attacks.result["answer"] == 42
    expected = f"Info: 3DiFACE dependencies installed into {attacks.result['site']}; {SKIPPED}."
    assert expected in attacks.stdout.splitlines(), attacks.stdout[-3000:]
    _untouched_outside(entry, pip_ran=True)


def test_a_package_that_exists_only_as_source_is_not_built(attacks):
    entry = attacks.result["source_only"]
    status, message = entry["result"]
    assert status == ["CANCELLED"]
    assert_one_sentence(message)
    assert message.startswith(f"Installing dependencies failed (No matching distribution found for evil==1.0); {SKIPPED}; "
                              "the full log is "), message
    _untouched_outside(entry, pip_ran=True)


@pytest.mark.parametrize("name, failure", [
    ("broken_import", "threediface_broken (needs libthreediface_missing.so) does not import"),
    ("missing_module", "threediface_gone (No module named 'threediface_gone') does not import"),
])
def test_installed_is_reported_only_when_every_required_module_imports(attacks, name, failure):
    entry = attacks.result[name]
    status, message = entry["result"]
    assert status == ["CANCELLED"], entry
    assert_one_sentence(message)
    assert message.startswith(f"The install finished but {failure}, so the dependencies are not usable; "), message
    reported = [line for line in attacks.stdout.splitlines() if line.startswith("Info: 3DiFACE dependencies installed")]
    assert len(reported) == 1, reported  # only the install of the probe wheel, earlier
    _untouched_outside(entry, pip_ran=True)


def test_the_command_line_refuses_pip_options_before_pip_runs(attacks):
    entry = attacks.result["cli_target"]
    status, out, err = entry["result"]
    assert status == 1 and out == ""
    assert err.startswith("error: '--target'" + REQUIREMENT_REFUSED) and err.count("\n") == 1, err
    assert_one_sentence(err.strip().removeprefix("error: "))
    _untouched_outside(entry, pip_ran=False)


def test_the_command_line_builds_nothing_from_a_folder_of_source_archives(attacks):
    entry = attacks.result["cli_sources"]
    status, out, err = entry["result"]
    assert status == 1 and out == ""
    message = err.strip().removeprefix("error: ")
    assert_one_sentence(message)
    assert message.startswith("Installing dependencies failed (No matching distribution found for evil==1.0); "
                              f"{SKIPPED}; the full log is "), message
    _untouched_outside(entry, pip_ran=True)


def test_the_command_line_installs_wheels_and_names_what_it_skipped(attacks):
    entry = attacks.result["cli_wheels"]
    status, out, err = entry["result"]
    assert status == 0 and err == "", entry
    assert out.splitlines()[0] == f"3DiFACE dependencies installed into {attacks.result['site']}; {SKIPPED}."
    _untouched_outside(entry, pip_ran=True)


def test_pip_ignores_the_callers_pip_variables_config_files_and_python_path(hostile):
    entry = hostile.result["unpinned"]
    assert entry["result"] == [["FINISHED"], ""], entry
    # The environment's links and both config files offered version 2.0 (ANSWER 666), its PYTHONPATH
    # a pip that writes a marker: none of them was obeyed.
    assert hostile.result["answer"] == 42 and hostile.result["inside"]
    _untouched_outside(entry, pip_ran=True)
