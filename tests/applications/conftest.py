"""Fixtures of the studio's browser tests: one studio server and one Chromium per test module."""

import pytest


@pytest.fixture(scope="module")
def server():
    from studio_pages import start_studio, stop_studio

    url, instance, thread = start_studio()
    yield url
    stop_studio(instance, thread)


@pytest.fixture(scope="module")
def browser():
    from playwright.sync_api import sync_playwright
    from studio_pages import launch

    with sync_playwright() as p:
        b = launch(p)
        yield b
        b.close()
