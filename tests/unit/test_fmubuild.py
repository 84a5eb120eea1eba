"""Building our FMUs from C, staleness, atomic output, and the FMU checks."""

import shutil
import zipfile
from pathlib import Path

import pytest
from fmpy.validation import validate_fmu

from twin.core.errors import FmuError
from twin.fmu.build import build_all, build_one, check_fmu, ensure_built, fmu_sha256, source_dir_for

ROOT = Path(__file__).resolve().parents[2]


def copy_source(name, tmp_path):
    target = tmp_path / "fmus" / name
    shutil.copytree(ROOT / "fmus" / name, target)
    return target


def test_both_fmus_build_and_pass_every_check(built_fmus):
    assert set(built_fmus) >= {"needle", "torsion"}
    for result in built_fmus.values():
        assert result.path == ROOT / "fmus" / "build" / f"{result.name}.fmu"
        assert check_fmu(result.path) == []
        assert result.sha256 == fmu_sha256(result.path)
        names = zipfile.ZipFile(result.path).namelist()
        assert f"binaries/linux64/{result.name}.so" in names
        assert "modelDescription.xml" in names and f"sources/fmu_{result.name}.c" in names


def test_an_up_to_date_fmu_is_not_rebuilt_and_a_changed_source_is(tmp_path):
    source = copy_source("torsion", tmp_path)
    first = build_one(source, tmp_path / "build")
    again = build_one(source, tmp_path / "build")
    assert first.rebuilt and not again.rebuilt and again.sha256 == first.sha256
    c_file = source / "sources" / "fmu_torsion.c"
    c_file.write_text(c_file.read_text() + "\n/* changed */\n")
    changed = build_one(source, tmp_path / "build")
    assert changed.rebuilt and changed.source_sha256 != first.source_sha256


def test_build_leaves_no_temporary_files_and_is_reproducible(tmp_path):
    source = copy_source("torsion", tmp_path)
    first = build_one(source, tmp_path / "build")
    forced = build_one(source, tmp_path / "build", force=True)
    assert forced.rebuilt and forced.sha256 == first.sha256
    assert sorted(p.name for p in (tmp_path / "build").iterdir()) == ["torsion.fmu"]


def test_build_all_discovers_sources_and_defaults_to_the_build_folder(tmp_path):
    copy_source("torsion", tmp_path)
    (tmp_path / "fmus" / "notes").mkdir()
    results = build_all(tmp_path / "fmus")
    assert [(r.name, r.path) for r in results] == [
        ("torsion", tmp_path / "fmus" / "build" / "torsion.fmu")
    ]


def test_ensure_built_builds_a_missing_fmu_from_its_sources(tmp_path):
    copy_source("torsion", tmp_path)
    target = tmp_path / "fmus" / "build" / "torsion.fmu"
    assert source_dir_for(target) == tmp_path / "fmus" / "torsion"
    assert ensure_built(target) == target and target.is_file()


def test_ensure_built_names_the_path_and_what_was_expected(tmp_path):
    missing = tmp_path / "build" / "ghost.fmu"
    with pytest.raises(FmuError) as err:
        ensure_built(missing)
    assert str(missing) in str(err.value)
    assert "expected a built .fmu file, or FMU sources in" in str(err.value)
    assert str(tmp_path / "ghost") in str(err.value)


def test_a_compile_error_raises_with_gcc_messages(tmp_path):
    source = copy_source("torsion", tmp_path)
    (source / "sources" / "broken.c").write_text("int broken(void) { return nope; }\n")
    with pytest.raises(FmuError, match=r"(?s)cannot build torsion: gcc exited with 1.*nope"):
        build_one(source, tmp_path / "build")
    assert not (tmp_path / "build").exists() or not any((tmp_path / "build").iterdir())


def test_an_invalid_model_description_fails_the_build_and_writes_nothing(tmp_path):
    source = copy_source("torsion", tmp_path)
    md = source / "modelDescription.xml"
    text = md.read_text()
    uses = text.count('unit="deg"')  # every variable in deg now names a unit nobody defines
    assert uses >= 5
    md.write_text(text.replace('<Unit name="deg">', '<Unit name="degree">'))
    with pytest.raises(FmuError, match=rf"torsion: the built FMU has {uses} problem\(s\)"):
        build_all(tmp_path / "fmus")
    assert list((tmp_path / "fmus" / "build").iterdir()) == []


def alias_fmu(built, tmp_path):
    """The needle FMU with roll_rad sharing insertion_mm's valueReference."""
    crafted = tmp_path / "alias.fmu"
    with zipfile.ZipFile(built) as src, zipfile.ZipFile(crafted, "w") as dst:
        for item in src.infolist():
            data = src.read(item)
            if item.filename == "modelDescription.xml":
                data = data.replace(
                    b'name="roll_rad" valueReference="1"', b'name="roll_rad" valueReference="0"'
                )
            dst.writestr(item, data)
    return crafted


def test_duplicate_value_reference_is_caught_though_fmpy_lets_it_through(built_fmus, tmp_path):
    crafted = alias_fmu(built_fmus["needle"].path, tmp_path)
    assert validate_fmu(str(crafted)) == []
    assert check_fmu(crafted) == [
        "valueReference 0 of type Real is used by both 'insertion_mm' and 'roll_rad' "
        "(an alias: setting one changes the other)"
    ]


def test_same_value_reference_in_different_types_is_no_alias(tmp_path):
    xml = (ROOT / "fmus" / "torsion" / "modelDescription.xml").read_text()
    # model is Integer vr 3; give a Real the same number.
    xml = xml.replace(
        'name="deadband_deg" valueReference="2"', 'name="deadband_deg" valueReference="3"'
    )
    folder = tmp_path / "extracted"
    folder.mkdir()
    (folder / "modelDescription.xml").write_text(xml)
    assert check_fmu(folder) == []


def test_missing_binary_is_reported(built_fmus, tmp_path):
    crafted = tmp_path / "nobinary.fmu"
    with zipfile.ZipFile(built_fmus["torsion"].path) as src, zipfile.ZipFile(crafted, "w") as dst:
        for item in src.infolist():
            if not item.filename.startswith("binaries/"):
                dst.writestr(item, src.read(item))
    assert check_fmu(crafted) == ["missing binaries/linux64/torsion.so"]


def test_every_fmu_ships_the_common_sources_and_compiles_from_its_zip_alone(built_fmus, tmp_path):
    import subprocess

    from twin.fmu.build import CC, CFLAGS, LDLIBS, fmi_include_dir

    common = sorted((ROOT / "fmus" / "common").glob("*.[ch]"))
    assert {p.name for p in common} >= {"fmi2_common.c", "fmi2_common.h"}
    assert "common" not in built_fmus
    for result in built_fmus.values():
        with zipfile.ZipFile(result.path) as zf:
            for file in common:
                assert zf.read(f"sources/{file.name}") == file.read_bytes()
            folder = tmp_path / result.name
            zf.extractall(folder)
        # Self-contained: sources/ alone (with the standard FMI headers) builds the binary.
        sources = sorted(str(p) for p in (folder / "sources").glob("*.c"))
        binary = tmp_path / f"{result.name}.so"
        cmd = [CC, *CFLAGS, f"-I{fmi_include_dir()}", *sources, "-o", str(binary), *LDLIBS]
        subprocess.run(cmd, check=True, capture_output=True)
        symbols = subprocess.run(
            ["nm", "-D", "--defined-only", str(binary)], check=True, capture_output=True, text=True
        ).stdout
        assert sum(" fmi2" in line for line in symbols.splitlines()) == 34


def test_a_change_in_the_common_sources_makes_every_fmu_stale(tmp_path):
    fmus = tmp_path / "fmus"
    names = sorted(p.parent.name for p in (ROOT / "fmus").glob("*/modelDescription.xml"))
    for name in names:
        copy_source(name, tmp_path)
    shutil.copytree(ROOT / "fmus" / "common", fmus / "common")
    first = build_all(fmus)
    assert [r.name for r in first] == names and "common" not in names
    assert not any(r.rebuilt for r in build_all(fmus))
    c_file = fmus / "common" / "fmi2_common.c"
    c_file.write_text(c_file.read_text() + "\n/* changed */\n")
    changed = build_all(fmus)
    assert all(r.rebuilt for r in changed)
    for before, after in zip(first, changed, strict=True):
        assert after.source_sha256 != before.source_sha256
        assert zipfile.ZipFile(after.path).read("sources/fmi2_common.c") == c_file.read_bytes()
