"""The project's own files a user's clone needs: a licence, a citation, and a README that names the
paper instead of pointing at a folder beside the repository."""

import re

from tests.conftest import ROOT


def test_licence_is_bsd_3_clause_and_declared_in_the_package_metadata():
    text = (ROOT / "LICENSE").read_text()
    assert text.startswith("BSD 3-Clause License")
    assert "Neither the name of the copyright holder" in text
    assert 'license = "BSD-3-Clause"' in (ROOT / "pyproject.toml").read_text()


def test_citation_file_names_the_paper():
    text = (ROOT / "CITATION.cff").read_text()
    assert text.startswith("cff-version: 1.2.0")
    assert "Canceling induced master motion in force-reflecting teleoperation" in text
    assert re.search(r"family-names: Kuchenbecker", text) and re.search(r"family-names: Niemeyer", text)
    assert "year: 2004" in text


def test_readme_cites_the_paper_and_no_path_outside_the_clone():
    text = (ROOT / "README.md").read_text()
    flat = " ".join(text.split())
    assert 'Kuchenbecker and G. Niemeyer, "Canceling induced master motion in force-reflecting teleoperation"' in flat
    assert "IMECE" in flat
    assert "../shared/paper" not in text
