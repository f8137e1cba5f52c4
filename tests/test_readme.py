"""docs/configuration.md is the configuration reference generated from the schema."""

from pathlib import Path

from drilljax.config import config_reference_markdown

README = Path(__file__).resolve().parents[1] / "docs" / "configuration.md"
START, END = "<!-- config-reference:start -->", "<!-- config-reference:end -->"


def reference_block() -> str:
    body = config_reference_markdown().split("\n", 1)[1]  # drop its H1 title
    return f"{START}\n# Configuration reference\n{body.rstrip()}\n{END}"


def test_readme_configuration_reference_is_current():
    text = README.read_text()
    assert START in text and END in text
    current = text[text.index(START): text.index(END) + len(END)]
    assert current == reference_block(), "regenerate with: python tests/test_readme.py"


if __name__ == "__main__":
    text = README.read_text()
    new = text[: text.index(START)] + reference_block() + text[text.index(END) + len(END):]
    README.write_text(new)
    print("docs/configuration.md regenerated")
