"""The generated C through the flight toolchains (apogen.harness.flight): the float tree for a
Cortex-M4F (single-precision FPU: no double anywhere), the double tree for a Cortex-M7, both for
the host; what the objects call; the stack and code size of every function; and one function
cross-compiled for 32-bit ARM Linux and run under qemu-arm, bit for bit against the host.

Each tree is compiled once per run (2 compilers at a time), in a module fixture whose tests share
an xdist group. A test skips where its toolchain is not installed."""
import json

import pytest

from conftest import GENERATED
from apogen.harness.flight import build_and_run, classify, measure, missing_tools
from apogen.harness.flight.qemu import missing_run_tools

needs_m4f = pytest.mark.skipif(bool(missing_tools(["m4f", "host"])),
                               reason=f"missing {' '.join(missing_tools(['m4f', 'host']))}")
needs_m7 = pytest.mark.skipif(bool(missing_tools(["m7", "host"])),
                              reason=f"missing {' '.join(missing_tools(['m7', 'host']))}")
needs_qemu = pytest.mark.skipif(bool(missing_run_tools("qemu-arm") + missing_run_tools("host")),
                                reason=f"missing {' '.join(missing_run_tools('qemu-arm'))}")
double_group = pytest.mark.xdist_group("flight-double")


@pytest.fixture(scope="module")
def float_rep(float_dir):
    return measure(float_dir, ("m4f", "host"), jobs=2)


@pytest.fixture(scope="module")
def double_rep():
    return measure(GENERATED, ("m7", "host"), jobs=2)


def _names(gen_dir):
    return [f["name"] for f in json.loads((gen_dir / "manifest.json").read_text())["functions"]]


def _kinds(rep, target):
    """file -> classify() kind -> symbols, of what the objects leave undefined."""
    out = {}
    for f, syms in rep.undefined[target].items():
        for s in syms:
            out.setdefault(f, {}).setdefault(classify(s), []).append(s)
    return out


@pytest.mark.slow  # cross builds of whole trees: the slow tier
@needs_m4f
def test_float_tree_builds_for_m4f_with_float_libm_only(float_rep):
    kinds = _kinds(float_rep, "m4f")
    assert set(kinds) == {p.name for p in float_rep.gen_dir.glob("apo_*.c")}
    assert any("libm-float" in by for by in kinds.values())  # a sanity check of the reading
    for f, by in kinds.items():
        for bad in ("double-helper", "libm-double", "libm-long-double", "helper", "other"):
            assert bad not in by, (f, by)
    # the final link: the test image pulls no double helper and no double libm (newlib's float
    # functions are float-only), and it keeps every function
    image = float_rep.images["m4f"]
    assert image["double_helpers"] == [] and image["double_libm"] == [], image
    assert set(_names(float_rep.gen_dir)) <= set(image["added"])
    assert any(m.startswith("libm.a(") for m, _, _ in image["members"])


@pytest.mark.slow  # cross builds of whole trees: the slow tier
@needs_m7
@double_group
def test_double_tree_builds_for_m7_with_libm_only(double_rep):
    for target in ("m7", "host"):
        for f, by in _kinds(double_rep, target).items():
            assert set(by) <= {"libm-double", "libc", "generated"}, (target, f, by)
    image = double_rep.images["m7"]
    assert image["double_helpers"] == [], image  # fpv5-d16 does double in hardware
    assert set(_names(GENERATED)) <= set(image["added"])


@pytest.mark.slow  # cross builds of whole trees: the slow tier
@needs_m4f
def test_float_objects_call_no_libc(float_rep):
    # (before 28c0d80 gcc turned the zeroing loop apo_fill_zero into memset at -O2, -O3, -Os)
    assert float_rep.symbols_of_kind("libc") == {"m4f": {}, "host": {}}


@pytest.mark.slow  # cross builds of whole trees: the slow tier
@needs_m7
@double_group
def test_double_objects_call_no_libc(double_rep):
    assert double_rep.symbols_of_kind("libc") == {"m7": {}, "host": {}}


_SYNTHETIC = """#include <math.h>
#include "apo_x.h"

int apo_x_zero(float out[64])
{
    int i;
    for (i = 0; i < 64; ++i) {
        out[i] = 0.0f;
    }
    return 0;
}

int apo_x_double(float x, float out[1])
{
    out[0] = (float)sin((double)x * 2.0);
    return 0;
}
"""


@needs_m4f
def test_the_checks_catch_memset_and_double_in_a_float_tree(tmp_path):
    """A made-up float tree with the two faults: a zeroing loop gcc turns into memset, and
    double arithmetic through sin()."""
    (tmp_path / "apo_x.h").write_text("int apo_x_zero(float out[64]);\nint apo_x_double(float x, float out[1]);\n")
    (tmp_path / "apo_x.c").write_text(_SYNTHETIC)
    (tmp_path / "manifest.json").write_text(json.dumps(
        {"precision": "float", "functions": [{"name": "apo_x_zero"}, {"name": "apo_x_double"}]}))
    rep = measure(tmp_path, ("m4f",))
    assert rep.symbols_of_kind("libc") == {"m4f": {"apo_x.c": ["memset"]}}
    bad = rep.violations()["m4f"]["apo_x.c"]
    assert "sin" in bad and "memset" in bad and any(classify(s) == "double-helper" for s in bad), bad
    image = rep.images["m4f"]
    assert "sin" in image["double_libm"] and image["double_helpers"], image
    assert rep.functions["apo_x_zero"]["m4f"]["calls"] == ["memset"]


def _check_costs(rep, targets):
    names = _names(rep.gen_dir)
    assert list(rep.functions) == names
    entry = rep.manifest_entry()
    json.dumps(entry)  # plain data
    assert set(entry["toolchains"]) == set(targets) and all(entry["toolchains"].values())
    for name in names:
        for t in targets:
            c = rep.functions[name][t]
            assert c["code_bytes"] > 0 and 0 <= c["frame_bytes"] <= c["stack_bytes"], (name, t, c)
            # fixed-size arrays, no recursion: every stack use is known at compile time
            assert c["stack_kind"] == "static", (name, t, c)
            assert entry["functions"][name][t] == {"stack_bytes": c["stack_bytes"], "code_bytes": c["code_bytes"]}


@pytest.mark.slow  # cross builds of whole trees: the slow tier
@needs_m4f
def test_stack_and_size_of_every_function_float(float_rep):
    _check_costs(float_rep, ("m4f", "host"))


@pytest.mark.slow  # cross builds of whole trees: the slow tier
@needs_m7
@double_group
def test_stack_and_size_of_every_function_double(double_rep):
    _check_costs(double_rep, ("m7", "host"))


@pytest.mark.slow  # cross builds of whole trees: the slow tier
@needs_m7
@double_group
def test_the_committed_record_is_what_the_build_measures(double_rep):
    """The stack and code bytes in generated/measured.json (and so in the manifest) are those of
    this build, for every function, wherever the compiler is the recorded one."""
    from apogen import measured

    rec = measured.read(GENERATED)["functions"]
    digests = measured.digests(json.loads((GENERATED / "manifest.json").read_text()))
    compared = 0
    for name, per in double_rep.functions.items():
        r = rec[name]["resources"]
        assert r["code_sha256"] == digests[name], f"{name}: the record is of other code"
        for t, c in per.items():
            got = r["targets"][t]
            if got["compiler"] == double_rep.toolchains[t]:
                assert (got["stack_bytes"], got["code_bytes"]) == (c["stack_bytes"], c["code_bytes"]), (name, t)
                compared += 1
    assert compared >= len(double_rep.functions), "no target built with the recorded compilers"


# --------------------------------------------------------------------------------------------
# qemu-arm

_DRIVER = r"""
#include <stdio.h>
#include <string.h>
#include "apo_cwh.h"

static const REAL N[] = {1.0e-6, 0.0011, 0.00113, 0.01};
static const REAL T[] = {0.0, 1.0, 100.0, 1234.5, -500.25, 5400.0, 86400.0};

int main(void)
{
    unsigned i, j, k;
    for (i = 0; i < sizeof N / sizeof N[0]; ++i) {
        for (j = 0; j < sizeof T / sizeof T[0]; ++j) {
            REAL phi[36];
            int st = apo_cwh_stm(N[i], T[j], phi);
            printf("%d", st);
            for (k = 0; k < 36; ++k) {
                BITS b;
                memcpy(&b, &phi[k], sizeof b);
                printf(" " FMT, b);
            }
            printf("\n");
        }
    }
    return 0;
}
"""
_TYPES = {"double": ["-DREAL=double", "-DBITS=unsigned long long", '-DFMT="%016llx"'],
          "float": ["-DREAL=float", "-DBITS=unsigned int", '-DFMT="%08x"']}


@needs_qemu
def test_build_and_run_gives_the_exit_code_and_the_output(tmp_path):
    src = tmp_path / "p.c"
    src.write_text('#include <stdio.h>\nint main(void) { printf("hi %d\\n", (int)sizeof(void *)); return 3; }\n')
    arm = build_and_run([src], target="qemu-arm")
    assert (arm.returncode, arm.stdout) == (3, "hi 4\n")  # a 32-bit ARM program
    host = build_and_run([src], target="host")
    assert (host.returncode, host.stdout) == (3, "hi 8\n")


def _stm_both(gen_dir, precision, tmp_path):
    drv = tmp_path / "drv.c"
    drv.write_text(_DRIVER)
    sig = next(f for f in json.loads((gen_dir / "manifest.json").read_text())["functions"]
               if f["name"] == "apo_cwh_stm")["c_signature"]
    assert sig == f"int apo_cwh_stm({precision} n, {precision} t, {precision} phi[36]);"
    flags = ["-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", *_TYPES[precision]]
    runs = [build_and_run([drv, gen_dir / "apo_cwh.c"], [gen_dir], flags=flags, target=t)
            for t in ("qemu-arm", "host")]
    for r in runs:
        assert r.returncode == 0, r.stderr
    lines = runs[0].stdout.splitlines()
    assert len(lines) == 28 and all(len(line.split()) == 37 for line in lines)
    assert sum(line.split()[0] == "0" for line in lines) >= 14  # mostly inside the envelope
    return runs


@needs_qemu
@double_group
def test_cwh_stm_under_qemu_arm_matches_the_host_bit_for_bit_double(tmp_path):
    arm, host = _stm_both(GENERATED, "double", tmp_path)
    assert arm.stdout == host.stdout


@pytest.mark.slow  # cross builds of whole trees: the slow tier
@needs_qemu
def test_cwh_stm_under_qemu_arm_matches_the_host_bit_for_bit_float(float_dir, tmp_path):
    arm, host = _stm_both(float_dir, "float", tmp_path)
    assert arm.stdout == host.stdout
