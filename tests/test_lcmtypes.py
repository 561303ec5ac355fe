"""The .lcm files follow the house rules, the generated Python is fresh, and every type round-trips."""
import re

import numpy as np
import pytest

from conftest import REPO, load_tool
from ecs_runtime import ecs_lcm

LCM_FILES = sorted((REPO / "lcmtypes").glob("*.lcm"))
TYPE_NAMES = [p.stem for p in LCM_FILES]
FIELD_RE = re.compile(r"^\s*(?!const\b)(\w+)\s+(\w+)((?:\[[^\]]+\])*)\s*;")


def fields_with_comments(path):
    """(type, name, dims, comment-above) for every field of the struct in `path`."""
    lines = path.read_text().splitlines()
    body = lines[next(i for i, l in enumerate(lines) if l.strip().startswith("struct")):]
    out = []
    for i, line in enumerate(body):
        m = FIELD_RE.match(line)
        if m:
            above = body[i - 1].strip() if i else ""
            out.append((m.group(1), m.group(2), re.findall(r"\[([^\]]+)\]", m.group(3)), above.startswith("//")))
    return out


def test_every_lcm_file_has_a_generated_python_class():
    assert TYPE_NAMES, "no .lcm files"
    for name in TYPE_NAMES:
        assert hasattr(ecs_lcm, name), f"{name} missing from ecs_runtime.ecs_lcm"


def test_generated_python_is_not_stale():
    stale = load_tool("lcmtypes").stale_files()
    assert not stale, f"regenerate with `make lcmtypes`: {stale}"


@pytest.mark.parametrize("path", LCM_FILES, ids=TYPE_NAMES)
def test_house_rules(path):
    text = path.read_text()
    assert re.search(r"^package ecs_lcm;", text, re.M), "one package: ecs_lcm"
    fields = fields_with_comments(path)
    assert fields[0][:2] == ("int64_t", "utime"), "first field must be int64_t utime"
    names = {name for _, name, _, _ in fields}
    for ftype, name, dims, commented in fields:
        assert commented, f"{path.name}: field {name} has no comment (unit, frame, source)"
        for dim in dims:
            if not dim.isdigit():
                assert dim.startswith("num_") and dim in names, f"{path.name}: {name}[{dim}] needs a num_* field"


def filled(msg_type, seed):
    """An instance with every field set to a value unlike the default."""
    msg = msg_type()
    counts = {}
    for name, tname, dims in zip(msg_type.__slots__, msg_type.__typenames__, msg_type.__dimensions__):
        if name.startswith("num_"):
            continue

        def scalar(k):
            return {"string": f"s{seed}{k}", "boolean": True, "byte": (seed + k) % 256,
                    "float": 0.5 + k, "double": 0.25 + seed + k}.get(tname, seed + k + 1)

        if not dims:
            setattr(msg, name, scalar(0))
            continue
        sizes = [int(d) if isinstance(d, int) or str(d).isdigit() else counts.setdefault(d, 3) for d in dims]
        if tname == "byte" and len(sizes) == 1:
            setattr(msg, name, bytes(scalar(k) for k in range(sizes[0])))
        elif len(sizes) == 1:
            setattr(msg, name, [scalar(k) for k in range(sizes[0])])
        else:
            setattr(msg, name, [[scalar(i * sizes[1] + j) for j in range(sizes[1])] for i in range(sizes[0])])
    for dim, size in counts.items():
        setattr(msg, dim, size)
    return msg


@pytest.mark.parametrize("name", TYPE_NAMES)
def test_round_trip(name):
    msg_type = getattr(ecs_lcm, name)
    msg = filled(msg_type, seed=3)
    decoded = msg_type.decode(msg.encode())
    for field in msg_type.__slots__:
        want, got = getattr(msg, field), getattr(decoded, field)
        if isinstance(want, (list, float)):
            np.testing.assert_allclose(np.asarray(got, float), np.asarray(want, float), err_msg=field)
        else:
            assert got == want, field
    assert decoded.encode() == msg.encode()


@pytest.mark.parametrize("name", TYPE_NAMES)
def test_decode_rejects_another_type(name):
    msg_type = getattr(ecs_lcm, name)
    other = next(getattr(ecs_lcm, n) for n in TYPE_NAMES if n != name)
    with pytest.raises(ValueError):
        msg_type.decode(other().encode())


def test_spy_jar_has_a_class_for_every_type():
    import zipfile

    jar = REPO / "build" / "ecs_lcm.jar"
    assert jar.exists(), "build/ecs_lcm.jar missing: `make setup` builds it"
    newest_lcm = max(p.stat().st_mtime for p in LCM_FILES)
    assert jar.stat().st_mtime >= newest_lcm, "build/ecs_lcm.jar is older than lcmtypes/: `make jar`"
    classes = set(zipfile.ZipFile(jar).namelist())
    missing = [n for n in TYPE_NAMES if f"ecs_lcm/{n}.class" not in classes]
    assert not missing, f"no class in the spy jar for {missing}"
