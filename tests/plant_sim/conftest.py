"""The process tests of this folder run inside a network namespace of their own. The re-exec
into it happens before any test, with pytest's output capture suspended, so that the
re-executed run reports to the real terminal (and to ctest)."""
import pytest

import pendulum_testlib as tl


@pytest.hookimpl(trylast=True)
def pytest_configure(config):
    capman = config.pluginmanager.getplugin("capturemanager")
    if capman:
        capman.suspend_global_capture(in_=True)
    try:
        tl.enter_private_netns()
    finally:
        if capman:
            capman.resume_global_capture()
