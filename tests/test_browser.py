"""Notebook 04 in JupyterLab in headless Chromium, used as a user would.

The tests start JupyterLab on 127.0.0.1 (a free port, a random token, a temporary copy of
``notebooks/`` as its root, its own settings: no announcements, no update check) and open
``04_new_vehicle.ipynb`` in headless Chromium through Selenium.

* ``test_model_designer_in_jupyterlab`` runs the cell that imports the form and the last cell
  (an empty ``ModelDesigner()``), types a unicycle into the form, clicks **Analyze** and checks
  the growth vector that MathJax rendered; then it types ``cos(theta, 0`` into ``G(q)`` and
  checks the red message beside that field.  Finally it saves the notebook from JupyterLab,
  outputs and all, and checks that it still strips to what ``notebooks/build.py`` writes.
* ``test_a_closed_loop_stops_and_keeps_what_ran`` chooses the differential drive in the empty
  form, clicks **Simulate** and, once the form's progress bar has counted a few steps, **Stop**;
  then Simulate again and **Kernel > Interrupt** (the toolbar's square); then a cell that runs
  ``form.simulate()`` itself, interrupted while its progress bar is in that cell.  Every time
  the partial run is kept and plotted, and JupyterLab's log console stays empty.

Needs Debian's ``chromium`` and ``chromium-driver`` (``apt-get install chromium
chromium-driver``), ``pip install '.[test,notebooks,browser]'``; skipped otherwise.  Marked
``browser``: ``-m 'not browser'`` skips them.  On a failure the screenshot, the page's HTML and
the logs of JupyterLab and ChromeDriver stay in the test's temporary folder (their paths are
printed).  Chromium resolves no host name but 127.0.0.1.
"""

from __future__ import annotations

import contextlib
import importlib.util
import json
import os
import re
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
from selenium.common.exceptions import StaleElementReferenceException, TimeoutException  # noqa: E402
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
        "--LabApp.expose_app_in_browser=True",  # window.jupyterapp: the tests open the log console with it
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
    built = (root / NOTEBOOK).read_text(encoding="utf-8")
    with _evidence_on_failure(browser, tmp_path) as step:
        step["name"] = "open the notebook and start its kernel"
        cells = _open_notebook(browser, base, token, root)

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
        # MathJax's text of a formula: its MathML (r=2), after its glyphs in some renderings (𝑟 =2)
        assert "=(2,3)" in text.replace(" ", "") and re.search(r"degree of nonholonomy .*r\s*=\s*2$", text), text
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


# -- stopping a closed loop ------------------------------------------------------------------------
def _open_notebook(browser, base: str, token: str, root: Path):
    """Open notebook 04 with its kernel started; its code cells."""
    wait = WebDriverWait(browser, WAIT)
    code_cells = sum(cell.cell_type == "code" for cell in nbformat.read(root / NOTEBOOK, as_version=4).cells)
    browser.get(f"{base}/lab/tree/{NOTEBOOK}?token={token}")
    wait.until(lambda d: len(d.find_elements(By.CSS_SELECTOR, ".jp-NotebookPanel .jp-CodeCell")) == code_cells)

    def kernel_idle(d):
        _accept_dialogs(d)
        return d.find_elements(By.CSS_SELECTOR, ".jp-Notebook-ExecutionIndicator[data-status='idle']")

    wait.until(kernel_idle)
    return browser.find_elements(By.CSS_SELECTOR, ".jp-NotebookPanel .jp-CodeCell")


def _status(form) -> str:
    """The form's status line (the first HTML below the buttons)."""
    row = form.find_element(By.XPATH, ".//div[contains(@class, 'widget-hbox')][.//button[normalize-space()='Simulate']]")
    return row.find_element(By.XPATH, "following-sibling::div[1]").text


def _steps_shown(form) -> int:
    """The steps the form's progress bar has counted (0 while it shows none)."""
    texts = form.parent.execute_script(  # in one call: the labels change while the run goes on
        "return Array.from(arguments[0].querySelectorAll('.widget-html-content'), e => e.innerText)", form)
    for text in texts:
        words = text.split("/", 1)
        if len(words) == 2 and words[0].isdigit() and " steps [" in words[1]:
            return int(words[0])
    return 0


def _log_console(browser) -> list[str]:
    """The entries of JupyterLab's log console at its default level (warning): the outputs
    that no cell and no Output widget took."""
    browser.execute_script("window.jupyterapp.commands.execute('logconsole:open')")
    panel = WebDriverWait(browser, WAIT).until(lambda d: d.find_elements(By.CSS_SELECTOR, ".jp-LogConsolePanel"))[0]
    time.sleep(1.0)  # the panel fills in its entries after it opens
    return [entry.text for entry in panel.find_elements(By.CSS_SELECTOR, ".jp-OutputArea-child")]


def _partial_run_kept(form, total: int) -> int:
    """Wait for the status of a stopped run; check that it is plotted; return its steps."""
    wait = WebDriverWait(form.parent, WAIT, ignored_exceptions=(StaleElementReferenceException,))
    wait.until(lambda _: _status(form).startswith("stopped"))
    text = _status(form)
    steps = int(text.split(" after ", 1)[1].split()[0])
    assert 1 <= steps < total and "(kept and plotted)" in text, text
    wait.until(lambda _: len(form.find_elements(By.CSS_SELECTOR, ".widget-output img")) == 2)  # path and value
    assert f"{steps} steps" in form.text and "(interrupted)" in form.text  # the run's summary
    assert _steps_shown(form) == 0  # the progress bar is gone
    assert not any(bar.is_displayed() for bar in form.find_elements(By.CSS_SELECTOR, ".widget-hprogress"))
    return steps


def test_a_closed_loop_stops_and_keeps_what_ran(jupyterlab, browser, tmp_path):
    base, token, root, _ = jupyterlab
    wait = WebDriverWait(browser, WAIT, ignored_exceptions=(StaleElementReferenceException,))  # a running form changes
    with _evidence_on_failure(browser, tmp_path) as step:
        step["name"] = "open the notebook, run its first cell (the import) and its last (an empty form)"
        cells = _open_notebook(browser, base, token, root)
        _run_cell(browser, cells[0])
        wait.until(lambda d: cells[0].find_elements(By.XPATH, ".//button[normalize-space()='Analyze']"))
        _run_cell(browser, cells[-1])
        wait.until(lambda d: cells[-1].find_elements(By.XPATH, ".//button[normalize-space()='Analyze']"))
        form = cells[-1]

        step["name"] = "choose the differential drive (the paper's settings: 50 s in 500 steps)"
        form.find_element(By.XPATH, ".//select/option[starts-with(normalize-space(), 'diffdrive:')]").click()
        wait.until(lambda _: _field(form, "Horizon N").get_attribute("value") == "60")
        _settle(browser)
        total = 500

        for how in ("Stop", "Kernel > Interrupt"):
            step["name"] = f"Simulate, then {how} once the progress bar counts steps"
            _button(form, "Simulate").click()
            wait.until(lambda _: _steps_shown(form) >= 3)
            assert _button(form, "Stop").is_enabled() and not _button(form, "Analyze").is_enabled()
            # the kernel is free while the closed loop runs in the background
            assert browser.find_elements(By.CSS_SELECTOR, ".jp-Notebook-ExecutionIndicator[data-status='idle']")
            if how == "Stop":
                _button(form, "Stop").click()
            else:
                browser.find_element(By.CSS_SELECTOR,
                                     ".jp-NotebookPanel-toolbar [data-jp-item-name='interrupt'] jp-button").click()
            _partial_run_kept(form, total)
            wait.until(lambda _: _button(form, "Analyze").is_enabled() and not _button(form, "Stop").is_enabled())

        step["name"] = "a cell that runs the closed loop itself: Kernel > Interrupt while it runs"
        cells[-1].find_element(By.CSS_SELECTOR, ".jp-InputArea-editor .cm-content").click()
        ActionChains(browser).send_keys(Keys.ESCAPE).send_keys("b").perform()  # a new cell below
        wait.until(lambda d: len(d.find_elements(By.CSS_SELECTOR, ".jp-NotebookPanel .jp-CodeCell")) == len(cells) + 1)
        cell = browser.find_elements(By.CSS_SELECTOR, ".jp-NotebookPanel .jp-CodeCell")[-1]
        cell.find_element(By.CSS_SELECTOR, ".jp-InputArea-editor .cm-content").send_keys(
            'again = ModelDesigner("diffdrive"); again.simulate(); print("status:", again.status.value)')
        _run_cell(browser, cell)
        wait.until(lambda _: cell.find_elements(By.CSS_SELECTOR, ".jp-OutputArea .widget-hprogress"))  # tqdm's, in the cell
        wait.until(lambda _: re.search(r"\b[1-9][0-9]*/500\b", cell.find_element(By.CSS_SELECTOR, ".jp-OutputArea").text))
        browser.find_element(By.CSS_SELECTOR, ".jp-NotebookPanel-toolbar [data-jp-item-name='interrupt'] jp-button").click()
        wait.until(lambda _: "status:" in cell.find_element(By.CSS_SELECTOR, ".jp-OutputArea").text)
        output = cell.find_element(By.CSS_SELECTOR, ".jp-OutputArea").text
        assert "stopped at t = " in output and "(kept and plotted)" in output, output
        assert "Traceback" not in output and "KeyboardInterrupt" not in output, output
        assert not any(bar.is_displayed() for bar in form.find_elements(By.CSS_SELECTOR, ".widget-hprogress"))

        step["name"] = "nothing went to JupyterLab's log console"
        _settle(browser)
        assert _log_console(browser) == []
