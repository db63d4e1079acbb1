"""The model document: present, and every section the code and the report cite exists."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
CITATION = re.compile(r"docs/model\.md §(\d+(?:\.\d+)?)(?:[–-](\d+(?:\.\d+)?))?")


def _sections() -> set[str]:
    headings = re.findall(
        r"^#{2,3} (\d+(?:\.\d+)?)\.? ", (ROOT / "docs" / "model.md").read_text(encoding="utf-8"), re.M
    )
    return set(headings)


def test_every_cited_section_of_the_model_document_exists():
    sections = _sections()
    assert {"1", "3.5", "5.2", "6.1", "9"} <= sections  # the document has its numbered sections
    cited = []
    for path in [*ROOT.joinpath("montecarlo").rglob("*.py"), *ROOT.joinpath("templates").glob("*.html"),
                 *ROOT.joinpath("tests").glob("*.py"), ROOT / "README.md"]:  # fmt: skip
        for match in CITATION.finditer(path.read_text(encoding="utf-8")):
            cited += [(path.name, number) for number in match.groups() if number]
    assert len(cited) >= 20
    missing = [(name, number) for name, number in cited if number not in sections]
    assert not missing, missing


def test_no_file_cites_the_specification_outside_the_repository():
    for path in [*ROOT.joinpath("montecarlo").rglob("*.py"), *ROOT.joinpath("templates").glob("*.html")]:
        assert "MODEL.md" not in path.read_text(encoding="utf-8"), path.name
