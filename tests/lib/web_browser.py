"""A real browser for the web view's tests and benchmark: Debian's headless Chromium driven by
Selenium through Debian's chromedriver, with a fresh profile and none of the background traffic
Chromium would send to the internet (update checks, sync, field trials)."""
import os
import shutil
import tempfile

CHROMIUM = "/usr/bin/chromium"
CHROMEDRIVER = "/usr/bin/chromedriver"


def missing():
    """None, or the skip reason naming what is missing."""
    for p in (CHROMIUM, CHROMEDRIVER):
        if not os.path.exists(p):
            return f"missing: chromium ({p}; Debian packages chromium, chromium-driver)"
    try:
        import selenium  # noqa: F401
    except ImportError:
        return "missing: selenium (requirements.txt)"
    return None


class Browser:
    """One headless Chromium; `driver` is Selenium's. Use as a context manager."""

    def __init__(self, width=1500, height=1000):
        from selenium import webdriver
        from selenium.webdriver.chrome.service import Service
        self.profile = tempfile.mkdtemp(prefix="pendulum-chromium-")
        o = webdriver.ChromeOptions()
        o.binary_location = CHROMIUM
        for arg in ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
                    "--no-first-run", "--disable-background-networking",
                    "--disable-component-update", "--disable-sync",
                    "--disable-default-apps", "--disable-extensions",
                    "--metrics-recording-only", "--no-default-browser-check",
                    f"--window-size={width},{height}", f"--user-data-dir={self.profile}"):
            o.add_argument(arg)
        o.set_capability("goog:loggingPrefs", {"browser": "ALL"})
        self.driver = webdriver.Chrome(service=Service(CHROMEDRIVER), options=o)
        self.driver.set_page_load_timeout(30)

    def console_errors(self):
        """The page's console messages of level SEVERE since the last call."""
        return [e for e in self.driver.get_log("browser") if e.get("level") == "SEVERE"]

    def close(self):
        try:
            self.driver.quit()
        finally:
            shutil.rmtree(self.profile, ignore_errors=True)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
