"""The documentation against what the project ships: the statuses the docs say a function returns,
the envelope in every header comment, the commands of usage.md, the measured resources of
docs/flight.md, and no pointer to files the project does not ship."""
import json
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs"
GENERATED = ROOT / "generated"
PAGES = [ROOT / "README.md", *sorted(DOCS.glob("*.md"))]


def _manifest(folder: Path = GENERATED) -> dict:
    return json.loads((folder / "manifest.json").read_text(encoding="utf-8"))


def _statuses() -> dict[str, set[str]]:
    return {f["name"]: set(f["returns"]["statuses"]) for f in _manifest()["functions"]}


def _name_pattern(written: str) -> re.Pattern:
    """A function name as the docs write it (`apo_X_tpbvp`, `apo_lq_two_dof_{pi,hc1}_k{k}`) as a
    pattern over the generated names."""
    out = ""
    for part in re.split(r"(\{[^}]*\}|(?<=_)X(?=_))", written):
        if part == "X":
            out += "(?:cwh|ell|saa)"
        elif part.startswith("{") and "," in part:
            out += "(?:" + "|".join(re.escape(p.strip()) for p in part[1:-1].split(",")) + ")"
        elif part.startswith("{"):
            out += r"\d+"
        else:
            out += re.escape(part)
    return re.compile(out + r"\Z")


def _sections(text: str) -> list[str]:
    return re.split(r"\n(?=## )", text)


def _claimed_returns(text: str) -> set[str]:
    """The statuses a text says are returned: `APO_...` after "return(s)" in the same sentence,
    up to a negation ("never", "not", "no"); none after a negated "does not return"."""
    out = set()
    for sentence in re.split(r"(?<=[.;:])\s", text.replace("\n", " ")):
        for m in re.finditer(r"\breturns?\b(.*)", sentence):
            if re.search(r"\b(?:not|never|cannot|nor)\s+$", sentence[:m.start()]):
                continue
            said = re.split(r"\b(?:never|not|no|nor|without)\b", m.group(1))[0]
            out |= set(re.findall(r"`(APO_[A-Z_]+)`", said))
    return out


def _status_claims(page: Path) -> list[tuple[str, set[str], set[str]]]:
    """Per section of a page: its heading, the functions it names, the statuses it says they return."""
    names = _statuses()
    out = []
    for sec in _sections(page.read_text(encoding="utf-8")):
        named = {n for w in re.findall(r"`(apo_[A-Za-z0-9_{},]+)", sec) for n in names if _name_pattern(w).match(n)}
        if named:
            out.append((sec.splitlines()[0], named, _claimed_returns(sec)))
    return out


@pytest.mark.parametrize("page", ["kernels.md", "derivations.md", "conventions.md"])
def test_the_statuses_the_docs_say_a_function_returns_are_those_of_the_manifest(page):
    names = _statuses()
    claims = _status_claims(DOCS / page)
    assert claims, f"{page}: no section names a generated function"
    for heading, named, said in claims:
        listed = set().union(*(names[n] for n in named))
        assert said <= listed, (f"{page}, {heading!r}: says {sorted(said - listed)} can be returned, but no function "
                                f"it names lists it in manifest.json ({sorted(named)[:4]} ...)")


def test_the_status_claims_read_the_lq_gains_as_the_manifest_does():
    """The LQ gains' elimination is certified at generation: kernels.md must not say an
    ill-conditioned U returns APO_ERR_SINGULAR (the check above, on the statement it once made)."""
    names = _statuses()
    assert "APO_ERR_SINGULAR" not in names["apo_lq_rendezvous_gain"] | names["apo_lq_final_approach_gain"]
    old = ("- **LTI gains** (7-3): `apo_lq_rendezvous_gain` S = V' U'⁻¹ comes from a fixed-cost elimination with "
           "partial pivoting, and an ill-conditioned U returns `APO_ERR_SINGULAR`.")
    assert _claimed_returns(old) == {"APO_ERR_SINGULAR"}
    assert _claimed_returns("the gains return `APO_OK` or `APO_ERR_DOMAIN`, never `APO_ERR_SINGULAR`") == {
        "APO_OK", "APO_ERR_DOMAIN"}
    section = next(s for h, _, s in _status_claims(DOCS / "kernels.md") if h.startswith("## Finite-horizon LQ"))
    assert "APO_ERR_SINGULAR" not in section


def _comment(header_text: str, name: str) -> str:
    m = re.search(rf"/\*\n \* {name}: (?:(?!\*/).)*\*/\n(?:int|void) {name}\(", header_text, re.S)
    assert m, f"no header comment for {name}"
    return m.group(0)


def _envelope_lines_missing(folder: Path) -> list[str]:
    """Every constraint of every function's envelope (manifest.json) that its header comment lacks."""
    missing = []
    headers: dict[str, str] = {}
    for f in _manifest(folder)["functions"]:
        text = headers.setdefault(f["header"], (folder / f["header"]).read_text(encoding="utf-8"))
        comment = _comment(text, f["name"])
        env = f["envelope"]
        for arg, bound in env["inputs"].items():
            if bound is None:
                continue
            ranges = re.findall(rf"^ \*\s+{re.escape(arg)}(?:\[\d+\] \(each element\))? in \[([^,\]]+), ([^\]]+)\]",
                                comment, re.M)
            if not any((float(lo), float(hi)) == (bound[0], bound[1]) for lo, hi in ranges):
                missing.append(f"{f['name']}: {arg} in [{bound[0]!r}, {bound[1]!r}]")
        for text_ in env["conditions"] + env["excluded"]:
            if text_ not in comment:
                missing.append(f"{f['name']}: {text_}")
    return missing


def test_every_header_comment_states_its_functions_envelope():
    """Every input's range, every condition on several inputs (CWH 1e-05 <= n T <= 6 pi, ...) and
    every check inside the envelope, as manifest.json gives them, in the committed headers."""
    missing = _envelope_lines_missing(GENERATED)
    assert not missing, f"{len(missing)} envelope constraints missing from the headers, e.g. {missing[:5]}"


def test_a_generated_header_states_the_envelope(tmp_path):
    """The same on a fresh generation of one registry entry (the template, not the committed tree)."""
    import apogen

    apogen.generate(apogen.load_config(None), tmp_path / "gen", only=["cwh"])
    assert not _envelope_lines_missing(tmp_path / "gen")
    tpbvp = _comment((tmp_path / "gen" / "apo_cwh.h").read_text(), "apo_cwh_tpbvp")
    assert re.search(r"1e-05 <= n T <= 18\.8\d* rad", tpbvp), tpbvp


def test_the_manifest_excludes_only_what_a_function_can_return():
    """A singular set the envelope lists as checked carries a status the function returns (a
    solve certified at generation has no check, so it is not listed)."""
    for f in _manifest()["functions"]:
        for x in f["envelope"]["excluded"]:
            status = re.search(r"\((APO_[A-Z_]+)\)\Z", x).group(1)
            assert status in f["returns"]["statuses"], (f["name"], x)


def _subparsers() -> dict:
    """Command name -> its argparse parser, as `apogen --help` lists them."""
    import argparse

    from apogen import cli

    return next(a for a in cli.parser()._actions if isinstance(a, argparse._SubParsersAction)).choices


def test_usage_md_documents_every_command():
    usage = (DOCS / "usage.md").read_text(encoding="utf-8")
    rows = re.findall(r"^\| `apogen (\w+)", usage, re.M)
    names = list(_subparsers())
    assert "fuzz" in names
    missing = [n for n in names if n not in rows]
    assert not missing, f"docs/usage.md has no row in its command table for: {missing}"


def test_usage_md_documents_every_option_of_fuzz():
    usage = (DOCS / "usage.md").read_text(encoding="utf-8")
    row = next(r for r in usage.splitlines() if r.startswith("| `apogen fuzz"))
    options = [s for a in _subparsers()["fuzz"]._actions for s in a.option_strings if s.startswith("--")]
    # --config, --quiet and --help are common to the harness commands (documented once)
    assert [o for o in options if o not in row and o not in ("--config", "--quiet", "--help")] == []


#: what the docs must not point to: files and texts the project does not ship
UNSHIPPED = [r"\bSPEC\b", r"\.\./shared\b", r"\bthe seed's\b", r"\b(?:the|an) issue's\b",
             r"\bissue \d+\b"]


def test_no_doc_points_to_what_the_project_does_not_ship():
    found = []
    for page in PAGES:
        for i, line in enumerate(page.read_text(encoding="utf-8").splitlines(), 1):
            found += [f"{page.relative_to(ROOT)}:{i}: {line.strip()}" for pat in UNSHIPPED if re.search(pat, line)]
    assert not found, "\n".join(found)


def _flight_table() -> dict[str, list[int]]:
    rows = {}
    for line in (DOCS / "flight.md").read_text(encoding="utf-8").splitlines():
        m = re.match(r"\| `(apo_\w+)` \|((?: *\d+ *\|){8})\s*$", line)
        if m:
            rows[m.group(1)] = [int(x) for x in m.group(2).split("|") if x.strip()]
    return rows


def test_the_flight_table_is_the_manifests_measured_resources():
    """docs/flight.md's M7 stack and code and host (double) stack columns are the committed
    manifest's measurements (`measured.resources`, of the code whose SHA-256 they carry), and the
    code they were measured on is named."""
    table = _flight_table()
    functions = {f["name"]: f for f in _manifest()["functions"]}
    assert set(table) == set(functions)
    for name, (_, _, _, m7_stack, m7_code, _, _, host_stack) in table.items():
        res = (functions[name]["measured"] or {}).get("resources")
        assert res, f"{name}: no measured.resources in the manifest: measure again (python3 -m apogen.harness.flight)"
        targets = res["targets"]
        assert (m7_stack, m7_code, host_stack) == (targets["m7"]["stack_bytes"], targets["m7"]["code_bytes"],
                                                   targets["host"]["stack_bytes"]), name
    flight = (DOCS / "flight.md").read_text(encoding="utf-8")
    digest = functions["apo_cwh_stm"]["measured"]["code_sha256"]
    assert f"`{digest[:8]}...`" in flight, "docs/flight.md names the code its table was measured on"


def test_every_page_is_in_both_tables_of_contents():
    pages = {p.name for p in DOCS.glob("*.md")} - {"README.md"}
    for index, prefix in ((DOCS / "README.md", ""), (ROOT / "README.md", "docs/")):
        linked = set(re.findall(rf"\]\({re.escape(prefix)}([\w-]+\.md)\)", index.read_text(encoding="utf-8")))
        assert pages <= linked, f"{index.relative_to(ROOT)} does not list {sorted(pages - linked)}"
