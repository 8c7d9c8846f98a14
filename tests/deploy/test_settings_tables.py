"""The documents list every setting as it is declared: their tables are the generated ones."""

from __future__ import annotations

import pytest

from advisor_server.config import OpenAIOptions, ServerConfig
from phone_side.car.settings import DriveSettings
from phone_side.lab.evaluation.settings import TrialSettings
from shared import settings_table
from tests.deploy.conftest import REPO


@pytest.mark.parametrize(
    ("doc", "declaration"),
    [
        ("car.md", DriveSettings),
        ("results.md", TrialSettings),
        ("advisor.md", ServerConfig),
        ("advisor.md", OpenAIOptions),
    ],
)
def test_the_document_holds_the_table_of_the_declaration(doc: str, declaration: type) -> None:
    table = settings_table(declaration)
    assert table in (REPO / "docs" / doc).read_text(), f"docs/{doc} should hold:\n{table}"
