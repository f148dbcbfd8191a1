"""Notebook 04 in JupyterLab in headless Chromium, used as a user would.

The test starts JupyterLab on 127.0.0.1 (a free port, a random token, a temporary copy of
``notebooks/`` as its root, its own settings: no announcements, no update check), opens
``04_new_vehicle.ipynb`` in headless Chromium through Selenium, runs the cell that imports
the form and the last cell (an empty ``ModelDesigner()``), types a unicycle into the form,
clicks **Analyze** and checks the growth vector that MathJax rendered; then it types
``cos(theta, 0`` into ``G(q)`` and checks the red message beside that field.  Finally it saves
the notebook from JupyterLab, outputs and all, and checks that it still strips to what
``notebooks/build.py`` writes.

Needs Debian's ``chromium`` and ``chromium-driver`` (``apt-get install chromium
chromium-driver``), ``pip install '.[test,notebooks,browser]'``; skipped otherwise.  Marked
``browser``: ``-m 'not browser'`` skips it.  On a failure the screenshot, the page's HTML and
the logs of JupyterLab and ChromeDriver stay in the test's temporary folder (their paths are
printed).  Chromium resolves no host name but 127.0.0.1.
"""

from __future__ import annotations

import contextlib
import importlib.util
import json
import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest

pytestmark = pytest.mark.browser

NOTEBOOKS = Path(__file__).resolve().parents[1] / "notebooks"
NOTEBOOK = "04_new_vehicle.ipynb"
APT = "apt-get install chromium chromium-driver"

selenium = pytest.importorskip("selenium", reason="selenium is not installed (pip install '.[browser]')")
pytest.importorskip("jupyterlab", reason="JupyterLab is not installed (pip install '.[notebooks]')")
nbformat = pytest.importorskip("nbformat", reason="nbformat is not installed (pip install '.[test]')")

from selenium import webdriver  # noqa: E402
from selenium.webdriver.common.action_chains import ActionChains  # noqa: E402
from selenium.webdriver.common.by import By  # noqa: E402
from selenium.common.exceptions import TimeoutException  # noqa: E402
from selenium.webdriver.common.keys import Keys  # noqa: E402
from selenium.webdriver.support.ui import WebDriverWait  # noqa: E402

CHROMIUM = next(filter(None, map(shutil.which, ("chromium", "chromium-browser"))), None)
CHROMEDRIVER = shutil.which("chromedriver")
if CHROMIUM is None or CHROMEDRIVER is None:
    pytest.skip(f"needs Chromium and ChromeDriver on PATH (Debian: {APT}); "
                f"found chromium={CHROMIUM}, chromedriver={CHROMEDRIVER}", allow_module_level=True)

WAIT = 60  # seconds for one step (JupyterLab's start, the kernel's, a cell's output)


# -- JupyterLab -------------------------------------------------------------------------------
def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _request(url: str, token: str, method: str = "GET", timeout: float = 2.0):
    request = urllib.request.Request(url, method=method, headers={"Authorization": f"token {token}"})
    with urllib.request.urlopen(request, timeout=timeout) as response:
        return response.status


def _descendants(pid: int) -> list[int]:
    """The processes below ``pid`` (Linux ``/proc``; empty elsewhere)."""
    children: dict[int, list[int]] = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            ppid = int(stat.read_text().rsplit(")", 1)[1].split()[1])
        except (OSError, IndexError, ValueError):
            continue
        children.setdefault(ppid, []).append(int(stat.parent.name))
    found, todo = [], [pid]
    while todo:
        for child in children.get(todo.pop(), []):
            found.append(child)
            todo.append(child)
    return found


def _stop(process: subprocess.Popen, base: str, token: str) -> None:
    """Stop JupyterLab and its kernels: the server's own shutdown, then its process group and
    those of its descendants (a kernel leads a group of its own) by SIGTERM, then SIGKILL."""
    groups = {process.pid}
    for pid in _descendants(process.pid):
        with contextlib.suppress(OSError):
            groups.add(os.getpgid(pid))
    groups.discard(os.getpgrp())  # never the test's own group
    with contextlib.suppress(Exception):
        _request(f"{base}/api/shutdown", token, method="POST", timeout=5)
    with contextlib.suppress(subprocess.TimeoutExpired):
        process.wait(10)
    for sig in (signal.SIGTERM, signal.SIGKILL):
        for group in groups:
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(group, sig)
        with contextlib.suppress(subprocess.TimeoutExpired):
            process.wait(5)
            break
    process.wait(5)


@pytest.fixture
def jupyterlab(tmp_path):
    """JupyterLab serving a copy of notebooks/ on 127.0.0.1; yields ``(url, token, root, log)``."""
    root = tmp_path / "notebooks"
    shutil.copytree(NOTEBOOKS, root, ignore=shutil.ignore_patterns(".ipynb_checkpoints", "designer-export"))
    home = tmp_path / "jupyter"
    settings = home / "settings" / "@jupyterlab"
    for plugin, values in (("notebook-extension/tracker", {"windowingMode": "none", "autoStartDefaultKernel": True}),
                           ("apputils-extension/notification", {"fetchNews": "false", "checkForUpdates": False})):
        path = settings / f"{plugin}.jupyterlab-settings"
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(values), encoding="utf-8")
    env = dict(os.environ, JUPYTER_CONFIG_DIR=str(home / "config"), JUPYTER_RUNTIME_DIR=str(home / "runtime"),
               IPYTHONDIR=str(home / "ipython"), DESIGNER_NOTEBOOK_QUICK="1")
    env.pop("MPLBACKEND", None)  # the kernel's inline plots, as in a user's JupyterLab
    port, token = _free_port(), secrets.token_hex(24)
    command = [
        sys.executable, "-m", "jupyterlab", "--no-browser",
        f"--IdentityProvider.token={token}", "--ServerApp.ip=127.0.0.1", f"--ServerApp.port={port}",
        "--ServerApp.port_retries=0", f"--ServerApp.root_dir={root}",
        f"--LabApp.user_settings_dir={home / 'settings'}", f"--LabApp.workspaces_dir={home / 'workspaces'}",
        "--LabApp.extension_manager=readonly",
    ]
    if hasattr(os, "geteuid") and os.geteuid() == 0:
        command.append("--allow-root")  # CI runs as root
    log = tmp_path / "jupyterlab.log"
    base = f"http://127.0.0.1:{port}"
    with open(log, "wb") as out:
        process = subprocess.Popen(command, env=env, cwd=root, stdin=subprocess.DEVNULL, stdout=out,
                                   stderr=subprocess.STDOUT, start_new_session=True)
    try:
        deadline = time.monotonic() + WAIT
        while True:
            if process.poll() is not None:
                pytest.fail(f"JupyterLab exited with {process.returncode}:\n{log.read_text(errors='replace')[-3000:]}")
            with contextlib.suppress(OSError):
                if _request(f"{base}/api/status", token) == 200:
                    break
            if time.monotonic() > deadline:
                pytest.fail(f"JupyterLab did not answer within {WAIT} s:\n{log.read_text(errors='replace')[-3000:]}")
            time.sleep(0.25)
        yield base, token, root, log
    finally:
        _stop(process, base, token)


# -- Chromium -----------------------------------------------------------------------------------
@pytest.fixture
def browser(tmp_path, monkeypatch):
    monkeypatch.setenv("SE_OFFLINE", "true")  # Selenium Manager must not look for drivers online
    options = webdriver.ChromeOptions()
    options.binary_location = CHROMIUM
    for argument in (
        "--headless=new", "--no-sandbox", "--disable-dev-shm-usage", "--window-size=1400,1100",
        f"--user-data-dir={tmp_path / 'chromium'}", "--no-first-run", "--no-default-browser-check",
        "--disable-background-networking", "--disable-component-update", "--disable-sync",
        "--disable-default-apps", "--disable-extensions",
        "--host-resolver-rules=MAP * ~NOTFOUND , EXCLUDE 127.0.0.1",  # loopback only
    ):
        options.add_argument(argument)
    service = webdriver.ChromeService(executable_path=CHROMEDRIVER, log_output=str(tmp_path / "chromedriver.log"))
    driver = webdriver.Chrome(options=options, service=service)
    try:
        yield driver
    finally:
        driver.quit()


@contextlib.contextmanager
def _evidence_on_failure(driver, folder: Path):
    """Keep a screenshot and the page's HTML if the block fails; ``step["name"]`` says where."""
    step = {"name": "start"}
    try:
        yield step
    except Exception:
        shot, page = folder / "failure.png", folder / "failure.html"
        with contextlib.suppress(Exception):
            driver.save_screenshot(str(shot))
        with contextlib.suppress(Exception):
            page.write_text(driver.page_source, encoding="utf-8")
        print(f"browser test failed at step {step['name']!r}; kept {shot}, {page}, "
              f"{folder / 'jupyterlab.log'} and {folder / 'chromedriver.log'}")
        raise


# -- the test ------------------------------------------------------------------------------------
def _accept_dialogs(driver) -> None:
    for button in driver.find_elements(By.CSS_SELECTOR, ".jp-Dialog .jp-Dialog-button.jp-mod-accept"):
        button.click()  # "Select Kernel", should JupyterLab ask: its proposal, Python 3


def _run_cell(driver, cell, attempts: int = 3) -> None:
    """Click into a code cell's editor and press Ctrl+Enter (run it, stay there: Shift+Enter on
    the last cell would add a new cell to the notebook), as a user runs one cell; again
    if JupyterLab did not take it (the prompt still ``[ ]``: the kernel was not attached yet)."""
    prompt = cell.find_element(By.CSS_SELECTOR, ".jp-InputArea-prompt")
    for attempt in range(attempts):
        _accept_dialogs(driver)
        driver.execute_script("arguments[0].scrollIntoView({block: 'center'})", cell)
        cell.find_element(By.CSS_SELECTOR, ".jp-InputArea-editor .cm-content").click()
        ActionChains(driver).key_down(Keys.CONTROL).send_keys(Keys.ENTER).key_up(Keys.CONTROL).perform()
        try:
            WebDriverWait(driver, 10).until(lambda _: prompt.text.strip() not in ("", "[ ]:"))
            return
        except TimeoutException:
            print(f"attempt {attempt + 1} to run a cell: its prompt stayed {prompt.text!r}")
    raise AssertionError(f"JupyterLab did not run the cell (prompt {prompt.text!r})")


def _settle(driver, quiet: float = 1.0) -> None:
    """Wait until the kernel has been idle for ``quiet`` seconds.  The browser sends typed
    values to the kernel one message at a time (ipywidgets holds back the next while one is
    pending), but a button's click at once: clicked too soon, Analyze would see half a word."""
    selector = ".jp-Notebook-ExecutionIndicator[data-status='idle']"
    since = None
    deadline = time.monotonic() + WAIT
    while time.monotonic() < deadline:
        if driver.find_elements(By.CSS_SELECTOR, selector):
            since = since or time.monotonic()
            if time.monotonic() - since >= quiet:
                return
        else:
            since = None
        time.sleep(0.1)
    raise AssertionError(f"the kernel was not idle for {quiet} s within {WAIT} s")


def _field(form, label: str):
    """The input (or text area) of the form's field with this label."""
    return form.find_element(By.XPATH, f".//div[contains(@class, 'widget-inline-hbox')][label[normalize-space()="
                                       f"'{label}']]//*[self::input or self::textarea]")


def _button(form, text: str):
    return form.find_element(By.XPATH, f".//button[normalize-space()='{text}']")


def _strip(text: str) -> str:
    spec = importlib.util.spec_from_file_location("notebook_build", NOTEBOOKS / "build.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.strip(text)


def test_model_designer_in_jupyterlab(jupyterlab, browser, tmp_path):
    base, token, root, _ = jupyterlab
    wait = WebDriverWait(browser, WAIT)
    code_cells = sum(cell.cell_type == "code" for cell in nbformat.read(root / NOTEBOOK, as_version=4).cells)
    built = (root / NOTEBOOK).read_text(encoding="utf-8")
    with _evidence_on_failure(browser, tmp_path) as step:
        step["name"] = "open the notebook and start its kernel"
        browser.get(f"{base}/lab/tree/{NOTEBOOK}?token={token}")
        wait.until(lambda d: len(d.find_elements(By.CSS_SELECTOR, ".jp-NotebookPanel .jp-CodeCell")) == code_cells)

        def kernel_idle(d):
            _accept_dialogs(d)
            return d.find_elements(By.CSS_SELECTOR, ".jp-Notebook-ExecutionIndicator[data-status='idle']")

        wait.until(kernel_idle)
        cells = browser.find_elements(By.CSS_SELECTOR, ".jp-NotebookPanel .jp-CodeCell")

        step["name"] = "run the first code cell (the import and the car-trailer form)"
        _run_cell(browser, cells[0])
        wait.until(lambda d: cells[0].find_elements(By.XPATH, ".//button[normalize-space()='Analyze']"))

        step["name"] = "run the last cell (an empty form)"
        _run_cell(browser, cells[-1])
        wait.until(lambda d: cells[-1].find_elements(By.XPATH, ".//button[normalize-space()='Analyze']"))
        form = cells[-1]

        step["name"] = "type a unicycle and click Analyze"
        _field(form, "Name").send_keys("typed unicycle")
        _field(form, "States").send_keys("x, y, theta")
        _field(form, "Inputs").send_keys("v1, v2")
        G = _field(form, "G(q)")
        G.send_keys("cos(theta), 0\nsin(theta), 0\n0, 1")
        _settle(browser)
        _button(form, "Analyze").click()
        view = form.find_element(By.CSS_SELECTOR, ".widget-htmlmath")

        def growth_vector(_):
            for paragraph in view.find_elements(By.TAG_NAME, "p"):
                text = paragraph.get_attribute("textContent")  # with MathJax's MathML of each formula
                if text.startswith("growth vector") and paragraph.find_elements(By.TAG_NAME, "mjx-container"):
                    return text
            return False

        text = wait.until(growth_vector)
        assert "=(2,3)" in text.replace(" ", "") and "degree of nonholonomy r=2" in text, text
        assert "typed unicycle" in view.text

        step["name"] = "type cos(theta, 0 into G(q): the error beside it"
        row = G.find_element(By.XPATH, "./ancestor::div[contains(@class, 'widget-hbox')][1]")
        G.click()
        ActionChains(browser).key_down(Keys.CONTROL).send_keys("a").key_up(Keys.CONTROL).perform()
        G.send_keys("cos(theta, 0\nsin(theta), 0\n0, 1")
        _settle(browser)
        _button(form, "Analyze").click()
        error = row.find_element(By.CSS_SELECTOR, ".widget-html .widget-html-content")
        wait.until(lambda _: "never closed" in error.text)
        assert "'cos(theta, 0'" in error.text, error.text
        assert error.find_element(By.TAG_NAME, "span").value_of_css_property("color") == "rgba(176, 0, 32, 1)"
        assert "please correct the entry 'G(q)'" in form.text

        step["name"] = "save from JupyterLab: outputs in the file, still build.py's notebook"
        browser.find_element(By.CSS_SELECTOR, ".jp-NotebookPanel-toolbar [data-jp-item-name='save'] jp-button").click()

        def saved_with_outputs(_):
            try:
                nb = nbformat.read(root / NOTEBOOK, as_version=4)
            except Exception:  # caught while JupyterLab writes it
                return False
            return any(cell.get("outputs") for cell in nb.cells)

        wait.until(saved_with_outputs)
        assert _strip((root / NOTEBOOK).read_text(encoding="utf-8")) == built
