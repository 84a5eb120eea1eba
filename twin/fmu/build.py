"""Build our FMUs from C sources, atomically, and check any FMU.

An FMU source is a folder ``fmus/<name>/`` with ``modelDescription.xml`` and ``sources/*.c``
(headers beside them). :func:`build_all` compiles each with gcc against FMPy's bundled FMI
headers into ``binaries/linux64/<modelIdentifier>.so`` and zips it with the model description and
the sources into ``fmus/build/<name>.fmu``. The file is written to a temporary name in the same
folder and moved into place with :func:`os.replace`, so a parallel run never sees half an FMU.

Shared code: every FMI 2.0 FMU is compiled together with the ``*.c`` of ``fmus/common/`` (the
FMI 2.0 scaffolding all our FMUs share, see ``fmus/common/fmi2_common.h``), with ``-I`` on that
folder,
and its ``*.c``/``*.h`` are shipped in the FMU's ``sources/`` beside its own, so a source FMU
stays self-contained. The common folder is the ``common/`` beside the FMU's source folder, or the
repository's ``fmus/common/`` when there is none (a source folder copied elsewhere). It has no
``modelDescription.xml``, so it is never taken for an FMU. An FMI 3.0 source folder
(``fmiVersion="3.0"``) is built alone, into ``binaries/x86_64-linux/``.

Staleness: the zip comment holds a SHA-256 over the source files (the common ones included) and
the compiler flags; an FMU whose digest differs (or that is missing or unreadable) is rebuilt, so
a change in the common folder rebuilds every FMU.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
import xml.etree.ElementTree as ET
import zipfile
from dataclasses import dataclass
from pathlib import Path

from twin.core.errors import FmuError

PLATFORM = "linux64"
PLATFORM_FMI3 = "x86_64-linux"
CC = "gcc"
CFLAGS = ("-shared", "-fPIC", "-O2", "-fvisibility=hidden", "-Wall")
LDLIBS = ("-lm",)
_DIGEST_PREFIX = b"needle-twin-source-sha256:"
_ZIP_DATE = (1980, 1, 1, 0, 0, 0)
_TYPES = ("Real", "Integer", "Boolean", "String", "Enumeration")
COMMON = "common"
_REPO_COMMON_DIR = Path(__file__).resolve().parents[2] / "fmus" / COMMON
_COMMON_SUFFIXES = (".c", ".h")


@dataclass(frozen=True)
class BuildResult:
    """One FMU of :func:`build_all`.

    ``sha256`` is the digest of the ``.fmu`` file (what recordings store); ``source_sha256`` the
    digest of sources and flags that decides staleness.
    """

    name: str
    path: Path
    sha256: str
    source_sha256: str
    rebuilt: bool


def fmi_include_dir() -> Path:
    """FMPy's bundled FMI headers (``fmi2Functions.h`` ...)."""
    import fmpy  # type: ignore[import-untyped]

    return Path(os.path.dirname(fmpy.__file__)) / "c-code"


def fmu_sha256(path: Path | str) -> str:
    """SHA-256 of a file, hex."""
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()


def discover(fmus_dir: Path | str) -> list[Path]:
    """Source folders under ``fmus_dir``: with ``modelDescription.xml`` and ``sources/*.c``."""
    root = Path(fmus_dir)
    return sorted(
        d
        for d in root.iterdir()
        if d.is_dir()
        and d.name != COMMON
        and (d / "modelDescription.xml").is_file()
        and any(d.glob("sources/*.c"))
    )


def source_dir_for(fmu_path: Path | str) -> Path | None:
    """The source folder ``<X>/<name>/`` of a build path ``<X>/build/<name>.fmu``, if it exists."""
    path = Path(fmu_path)
    if path.parent.name != "build" or path.suffix != ".fmu":
        return None
    source = path.parent.parent / path.stem
    return source if (source / "modelDescription.xml").is_file() else None


def common_dir_for(source: Path | str) -> Path:
    """The shared sources an FMU source folder is built with.

    ``<X>/common/`` beside ``<X>/<name>/`` when it exists, else the repository's
    ``fmus/common/``.
    """
    beside = Path(source).parent / COMMON
    return beside if beside.is_dir() else _REPO_COMMON_DIR


def _is_fmi3(source: Path) -> bool:
    try:
        root = ET.parse(source / "modelDescription.xml").getroot()
    except (ET.ParseError, OSError):
        return False
    return root.get("fmiVersion") == "3.0"


def _source_files(source: Path) -> list[Path]:
    files = [source / "modelDescription.xml"]
    files += sorted(p for p in (source / "sources").iterdir() if p.is_file())
    return files


def _common_files(common: Path) -> list[Path]:
    if not common.is_dir():
        raise FmuError(f"the shared FMU sources {common}/ are missing")
    return sorted(p for p in common.iterdir() if p.is_file() and p.suffix in _COMMON_SUFFIXES)


def _sources_entries(source: Path) -> list[Path]:
    """The files of the FMU's ``sources/`` folder: its own, then the common ones."""
    own = _source_files(source)[1:]
    if _is_fmi3(source):
        return own
    common = _common_files(common_dir_for(source))
    clash = sorted({f.name for f in own} & {f.name for f in common})
    if clash:
        raise FmuError(
            f"cannot build {source.name}: sources/ has file(s) named like the shared ones in "
            f"{common_dir_for(source)}/: {', '.join(clash)}"
        )
    return own + common


def source_sha256(source: Path | str) -> str:
    """SHA-256 over an FMU source folder's files and the shared ones (names and contents) and the
    compiler flags."""
    source = Path(source)
    common = common_dir_for(source)
    digest = hashlib.sha256()
    digest.update(" ".join((CC, *CFLAGS, *LDLIBS)).encode())
    for file in _source_files(source):
        digest.update(b"\0" + file.relative_to(source).as_posix().encode() + b"\0")
        digest.update(file.read_bytes())
    for file in [] if _is_fmi3(source) else _common_files(common):
        digest.update(b"\0" + f"{COMMON}/{file.name}".encode() + b"\0")
        digest.update(file.read_bytes())
    return digest.hexdigest()


def _embedded_digest(fmu: Path) -> str | None:
    try:
        with zipfile.ZipFile(fmu) as zf:
            comment = zf.comment
    except (OSError, zipfile.BadZipFile):
        return None
    if not comment.startswith(_DIGEST_PREFIX):
        return None
    return comment[len(_DIGEST_PREFIX) :].decode("ascii", "replace")


def _model_identifier(model_description: Path) -> str:
    try:
        root = ET.parse(model_description).getroot()
    except ET.ParseError as exc:
        raise FmuError(f"{model_description}: malformed XML ({exc})") from None
    cs = root.find("CoSimulation")
    if cs is None or not cs.get("modelIdentifier"):
        raise FmuError(
            f"{model_description}: expected a <CoSimulation modelIdentifier=...> element"
        )
    return cs.get("modelIdentifier", "")


def _compile(source: Path, identifier: str, work: Path) -> Path:
    binary = work / f"{identifier}.so"
    common = common_dir_for(source)
    sources = sorted(str(p) for p in (source / "sources").glob("*.c"))
    if not _is_fmi3(source):
        sources += sorted(str(p) for p in common.glob("*.c"))
    cmd = [
        CC,
        *CFLAGS,
        f"-I{fmi_include_dir()}",
        f"-I{source / 'sources'}",
        f"-I{common}",
        *sources,
        "-o",
        str(binary),
        *LDLIBS,
    ]
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    except FileNotFoundError:
        raise FmuError(f"cannot build {source.name}: compiler '{CC}' not found") from None
    if proc.returncode != 0:
        raise FmuError(
            f"cannot build {source.name}: {CC} exited with {proc.returncode}:\n{proc.stderr}"
        )
    return binary


def _write_zip(target: Path, entries: list[tuple[str, Path, int]], comment: bytes) -> None:
    with zipfile.ZipFile(target, "w", zipfile.ZIP_DEFLATED) as zf:
        for arcname, file, mode in entries:
            info = zipfile.ZipInfo(arcname, date_time=_ZIP_DATE)
            info.external_attr = mode << 16
            info.compress_type = zipfile.ZIP_DEFLATED
            zf.writestr(info, file.read_bytes())
        zf.comment = comment


def build_one(source: Path | str, out_dir: Path | str, force: bool = False) -> BuildResult:
    """Build ``<out_dir>/<source name>.fmu`` from one source folder when missing or stale."""
    source = Path(source)
    out_dir = Path(out_dir)
    name = source.name
    target = out_dir / f"{name}.fmu"
    digest = source_sha256(source)
    if not force and target.is_file() and _embedded_digest(target) == digest:
        return BuildResult(name, target, fmu_sha256(target), digest, rebuilt=False)
    identifier = _model_identifier(source / "modelDescription.xml")
    sources = _sources_entries(source)
    out_dir.mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp(prefix=f"twin-build-{name}-"))
    fd, tmp_name = tempfile.mkstemp(dir=out_dir, prefix=f".{name}.", suffix=".fmu")
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        binary = _compile(source, identifier, work)
        entries = [("modelDescription.xml", source / "modelDescription.xml", 0o644)]
        platform = PLATFORM_FMI3 if _is_fmi3(source) else PLATFORM
        entries.append((f"binaries/{platform}/{identifier}.so", binary, 0o755))
        entries += [(f"sources/{f.name}", f, 0o644) for f in sources]
        _write_zip(tmp, entries, _DIGEST_PREFIX + digest.encode("ascii"))
        problems = check_fmu(tmp)
        if problems:
            raise FmuError(
                f"{name}: the built FMU has {len(problems)} problem(s):\n"
                + "\n".join(f"- {p}" for p in problems)
            )
        os.replace(tmp, target)
    finally:
        tmp.unlink(missing_ok=True)
        shutil.rmtree(work, ignore_errors=True)
    return BuildResult(name, target, fmu_sha256(target), digest, rebuilt=True)


def build_all(
    fmus_dir: Path | str, out_dir: Path | str | None = None, force: bool = False
) -> list[BuildResult]:
    """Build every FMU source under ``fmus_dir`` into ``out_dir`` (default ``fmus_dir/build``).

    Raises
    ------
    FmuError
        When a source does not compile (with gcc's messages) or a built FMU fails
        :func:`check_fmu`; nothing is written for that FMU then.
    """
    fmus_dir = Path(fmus_dir)
    out = Path(out_dir) if out_dir is not None else fmus_dir / "build"
    return [build_one(source, out, force=force) for source in discover(fmus_dir)]


def ensure_built(fmu_path: Path | str) -> Path:
    """Return ``fmu_path``, first (re)building it when it is a stale or missing build of ours.

    A path ``<X>/build/<name>.fmu`` with sources in ``<X>/<name>/`` is built when missing or
    stale; any other existing ``.fmu`` (a third-party one) is returned as is.

    Raises
    ------
    FmuError
        When the file does not exist and no source for it is known.
    """
    path = Path(fmu_path)
    source = source_dir_for(path)
    if source is not None:
        return build_one(source, path.parent).path
    if path.is_file():
        return path
    raise FmuError(
        f"FMU not found: {path} (expected a built .fmu file, or FMU sources in "
        f"{path.parent.parent / path.stem}/ with modelDescription.xml and sources/*.c)"
    )


def _read_model_description_xml(path: Path) -> bytes:
    if path.is_dir():
        return (path / "modelDescription.xml").read_bytes()
    if path.suffix == ".xml":
        return path.read_bytes()
    with zipfile.ZipFile(path) as zf:
        return zf.read("modelDescription.xml")


def duplicate_value_references(xml: bytes) -> list[str]:
    """Variables of one type that share a valueReference (an FMI 2.0 alias fmpy lets through).

    Integer and Enumeration share one value-reference space (both use ``fmi2GetInteger``).
    """
    root = ET.fromstring(xml)
    seen: dict[tuple[str, str], str] = {}
    problems = []
    variables = root.find("ModelVariables")
    for var in variables if variables is not None else ():
        kind = next((child.tag for child in var if child.tag in _TYPES), "?")
        space = "Integer" if kind == "Enumeration" else kind
        key = (space, var.get("valueReference", ""))
        name = var.get("name", "?")
        if key in seen:
            problems.append(
                f"valueReference {key[1]} of type {space} is used by both '{seen[key]}' and "
                f"'{name}' (an alias: setting one changes the other)"
            )
        else:
            seen[key] = name
    return problems


def check_fmu(path: Path | str) -> list[str]:
    """Problems of an FMU (``.fmu`` file or extracted folder); empty when it is fine.

    FMPy's validation (schema, names, model structure, units), our duplicate-valueReference
    check, and, for a ``.fmu`` file, the presence of the linux64 binary.
    """
    from fmpy.validation import validate_fmu  # type: ignore[import-untyped]

    path = Path(path)
    problems = list(validate_fmu(str(path)))
    try:
        xml = _read_model_description_xml(path)
    except (OSError, KeyError, zipfile.BadZipFile) as exc:
        return [*problems, f"cannot read modelDescription.xml: {exc}"]
    try:
        problems += duplicate_value_references(xml)
        root = ET.fromstring(xml)
    except ET.ParseError as exc:
        return [*problems, f"malformed modelDescription.xml: {exc}"]
    cs = root.find("CoSimulation")
    if cs is None:
        problems.append("no <CoSimulation> element: not a co-simulation FMU")
    elif path.is_file() and path.suffix != ".xml":
        platform = PLATFORM_FMI3 if root.get("fmiVersion") == "3.0" else PLATFORM
        binary = f"binaries/{platform}/{cs.get('modelIdentifier')}.so"
        with zipfile.ZipFile(path) as zf:
            if binary not in zf.namelist():
                problems.append(f"missing {binary}")
    return problems
