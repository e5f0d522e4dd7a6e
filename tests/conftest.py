"""Fixtures shared by the whole suite: one headless Debian Chromium per test session.

Playwright's sync API allows one driver per process, so every browser test (tests/browser and the
deployment tests through nginx) shares this one. A missing Chromium fails the tests, never skips.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
from playwright import sync_api

from tests.harness import CHROMIUM, CHROMIUM_ARGS


@pytest.fixture(scope="session")
def browser() -> Iterator[object]:
    if not Path(CHROMIUM).exists():
        pytest.fail(f"{CHROMIUM} is missing: run the README's test command (it installs chromium)")
    with sync_api.sync_playwright() as playwright:
        handle = playwright.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        yield handle
        handle.close()
