"""Screenshots of the MLflow UI's charts: a study's runs grouped by a tag, or one run's own charts.

The PNGs in docs/: mlflow_chart_view.png (a compare_encodings study grouped by encoding) and
mlflow_main_job.png (the main job's pipeline run, its het / seq / col sections).

Not part of the package (nothing imports it): a helper that drives a headless Chromium through
the same clicks a user makes in `mlflow ui` (see docs/mlflow_ui.md), and saves a PNG of the page.
Two routes:

- a study (the default):

      experiment list -> "Model training" -> the study's experiment -> Runs -> chart view
      -> (optional runs filter `tags.study = '<study>'`) -> Group by -> tag `encoding` -> charts filter

- one run (`--run-name PREFIX`, e.g. the main job's pipeline run):

      experiment list -> "Model training" -> the experiment -> Runs (table) -> the newest run whose
      name starts with PREFIX -> its "Model metrics" tab (one section per metric prefix: a
      pipeline run's `het/...`, `seq/...`, `col/...`) -> charts filter

Needs Chromium and its driver (Debian: `apt-get install chromium chromium-driver`, giving
/usr/bin/chromium and /usr/bin/chromedriver) and `pip install selenium`.

Run it against a running UI, e.g. after a small study in a scratch folder:

    mlflow ui --backend-store-uri sqlite:////tmp/shot/mlruns/mlflow.db --host 127.0.0.1 --port 5055 &
    python docs/mlflow_ui_screenshot.py --url http://127.0.0.1:5055 \\
        --experiment "compare_encodings (default world)" --study "" \\
        --group-by encoding --out docs/mlflow_chart_view.png

or after a smoke curriculum (`python -m pipelines.curriculum --preset smoke`) in another one:

    mlflow ui --backend-store-uri sqlite:////tmp/shot-main/mlruns/mlflow.db --host 127.0.0.1 --port 5056 &
    python docs/mlflow_ui_screenshot.py --url http://127.0.0.1:5056 \\
        --experiment warp-het-curriculum --run-name curriculum-3type-ste-seed0- \\
        --height 1500 --out docs/mlflow_main_job.png

It prints the page's URL at the end. `--save-view NAME` (study route) also saves the grouped view
in the experiment (Views -> Save as new view: an experiment tag `mlflow.sharedViewState.<key>`)
and prints its link, which reopens the same grouped chart view in any browser.
"""

from __future__ import annotations

import argparse
import sys
import time

from selenium import webdriver
from selenium.common.exceptions import (
    NoSuchElementException,
    StaleElementReferenceException,
    TimeoutException,
)
from selenium.webdriver.chrome.service import Service
from selenium.webdriver.common.action_chains import ActionChains
from selenium.webdriver.common.by import By
from selenium.webdriver.common.keys import Keys
from selenium.webdriver.support import expected_conditions as EC
from selenium.webdriver.support.ui import WebDriverWait

DEFAULT_CHARTS = r"^(cum_reward_per_1000|task_completion_per_1000|full_completions_per_1000|entropy)$"
# A pipeline run's metrics are `<stage>/<name>`: per stage two training curves and its evaluated reward.
DEFAULT_RUN_CHARTS = r"/(cum_reward_per_1000|task_completion_per_1000|eval_cum_reward)$"


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--url", default="http://127.0.0.1:5000", help="the MLflow UI (default: %(default)s)")
    p.add_argument("--experiment", default="compare_encodings (default world)", help="experiment name to click")
    p.add_argument("--study", default="",
                   help="runs filter tags.study = STUDY ('' for none: every run of a study's experiment is a cell)")
    p.add_argument("--group-by", default="encoding", help="tag to group the runs by (default: %(default)s)")
    p.add_argument("--run-name", metavar="PREFIX",
                   help="the run route instead: open the newest top-level run of the experiment whose name starts "
                        "with PREFIX (e.g. curriculum-3type-ste-seed0-) on its 'Model metrics' tab; --study, "
                        "--group-by and --save-view do not apply")
    p.add_argument("--charts", default=None,
                   help="'Search metric charts' filter (a regular expression matched against the metric keys; "
                        f"'' for none; default: {DEFAULT_CHARTS} for a study, {DEFAULT_RUN_CHARTS} with --run-name)")
    p.add_argument("--card-width", type=int, default=None,
                   help="drag the first card's resize handle to this many columns of the 3-column grid (1: leave "
                        "it); MLflow then lays every card out that wide, 2 a row, so the legends fit (default: 2 for "
                        "a study, 1 with --run-name)")
    p.add_argument("--out", default="docs/mlflow_chart_view.png")
    p.add_argument("--width", type=int, default=1600)
    p.add_argument("--height", type=int, default=1000)
    p.add_argument("--save-view", metavar="NAME", help="also save the view under NAME and print its link")
    p.add_argument("--chromium", default="/usr/bin/chromium")
    p.add_argument("--chromedriver", default="/usr/bin/chromedriver")
    p.add_argument("--timeout", type=float, default=60.0, help="seconds to wait for each step")
    args = p.parse_args(argv)
    if args.charts is None:
        args.charts = DEFAULT_RUN_CHARTS if args.run_name else DEFAULT_CHARTS
    if args.card_width is None:
        args.card_width = 1 if args.run_name else 2
    if args.run_name and args.save_view:
        p.error("--save-view saves a study's grouped chart view; it does not apply with --run-name")
    return args


class Page:
    def __init__(self, args: argparse.Namespace):
        options = webdriver.ChromeOptions()
        options.binary_location = args.chromium
        for flag in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                     "--hide-scrollbars", "--disable-extensions"):
            options.add_argument(flag)
        self.d = webdriver.Chrome(service=Service(args.chromedriver), options=options)
        # The viewport itself (not the window) gets the requested size, so the PNG is width x height.
        self.d.execute_cdp_cmd("Emulation.setDeviceMetricsOverride",
                               {"width": args.width, "height": args.height, "deviceScaleFactor": 1, "mobile": False})
        self.wait = WebDriverWait(self.d, args.timeout, ignored_exceptions=(StaleElementReferenceException,))

    def step(self, what: str) -> None:
        print(f"- {what}", flush=True)

    def by_text(self, text: str, tag: str = "*"):
        """The last visible element whose own text is `text`."""
        xpath = f"//{tag}[normalize-space(text())={xpath_literal(text)}]"
        return self.wait.until(lambda d: next(
            (e for e in reversed(d.find_elements(By.XPATH, xpath)) if e.is_displayed()), False), f"text {text!r}")

    def button(self, text: str):
        return self.wait.until(lambda d: next(
            (b for b in d.find_elements(By.CSS_SELECTOR, "button") if b.is_displayed() and b.text.strip() == text),
            False), f"button {text!r}")

    def css(self, selector: str):
        return self.wait.until(EC.element_to_be_clickable((By.CSS_SELECTOR, selector)), selector)

    def matching_runs(self) -> str:
        """N of the runs list's "N matching runs" footer, once it shows."""
        return self.wait.until(lambda d: d.execute_script(
            "const m = document.body.innerText.match(/(\\d+) matching runs?/); return m ? m[1] : false"),
            "the 'matching runs' count")

    def escape(self) -> None:
        ActionChains(self.d).send_keys(Keys.ESCAPE).perform()
        time.sleep(0.5)

    def close_assistant(self) -> None:
        """The "MLflow Assistant" side panel opens on a browser's first visit; it only takes room."""
        for b in self.d.find_elements(By.CSS_SELECTOR, "button[data-component-id='mlflow.assistant.chat_panel.close']"):
            if b.is_displayed():
                b.click()
                time.sleep(0.5)


def xpath_literal(text: str) -> str:
    return f"'{text}'" if "'" not in text else 'concat("' + '", "'.join(text.split('"')) + '")'


def run(args: argparse.Namespace) -> str:
    page = Page(args)
    d = page.d
    try:
        open_experiment(page, args)
        if args.run_name:
            run_charts(page, args)
        else:
            study_charts(page, args)
        if args.card_width > 1:
            widen_cards(page, args.card_width)
        wait_for_charts(page)
        park_mouse(page)
        d.execute_script("document.activeElement && document.activeElement.blur()")
        time.sleep(1)
        url = d.current_url
        d.save_screenshot(args.out)
        page.step(f"saved {args.out}")
        if args.save_view:
            print("view link:", save_view(page, args.save_view))
        return url
    except (TimeoutException, NoSuchElementException):
        failed = args.out.removesuffix(".png") + ".failed.png"
        d.save_screenshot(failed)
        print(f"the page when it failed: {failed}", file=sys.stderr)
        raise
    finally:
        d.quit()


def open_experiment(page: Page, args: argparse.Namespace) -> None:
    """Experiments -> Model training -> the experiment: its Runs page (the table view)."""
    d = page.d
    base = args.url.rstrip("/")
    page.step(f"open {base}/#/experiments")
    d.get(f"{base}/#/experiments")
    page.by_text(args.experiment, "a")
    page.close_assistant()
    page.step("sidebar: Model training (else MLflow 3 opens every experiment on the GenAI overview)")
    page.by_text("Model training").click()
    time.sleep(1)
    page.step(f"experiment {args.experiment!r}")
    page.by_text(args.experiment, "a").click()
    page.wait.until(lambda d: "/runs" in d.current_url, "the experiment's Runs page")
    page.wait.until(EC.presence_of_element_located((By.CSS_SELECTOR, "input[name='runs-view-mode'][value='CHART']")),
                    "the table / chart / artifacts switch")
    page.close_assistant()


def study_charts(page: Page, args: argparse.Namespace) -> None:
    """The experiment's chart view, the runs (optionally filtered) grouped by a tag, the charts filtered."""
    d = page.d
    page.step("chart view (the second button of the table / chart / artifacts switch)")
    d.find_element(By.XPATH, "//input[@name='runs-view-mode'][@value='CHART']/ancestor::label").click()
    page.wait.until(lambda d: "compareRunsMode=CHART" in d.current_url, "the chart view")
    before = page.matching_runs()  # the first search has answered (a later answer would undo the filter)
    if args.study:
        page.step(f"runs filter: tags.study = '{args.study}' ({before} matching runs before)")
        box = page.css("input[placeholder^='metrics.rmse']")
        box.clear()
        box.send_keys(f"tags.study = '{args.study}'", Keys.ENTER)
        page.wait.until(lambda d: "searchFilter=tags.study" in d.current_url, "the runs filter")
        try:
            WebDriverWait(d, 15).until(lambda d: page.matching_runs() != before)
        except TimeoutException:
            pass  # the filter kept every run
        page.step(f"{page.matching_runs()} matching runs")
    page.step(f"Group by -> tag {args.group_by}")
    page.button("Group by").click()
    items = page.wait.until(lambda d: [m for m in d.find_elements(By.CSS_SELECTOR, "[role=menuitemcheckbox]")
                                       if m.text.strip() == args.group_by], f"group-by item {args.group_by!r}")
    items[0].click()  # the first item of that name is under "Tags" (params follow)
    time.sleep(1)
    page.escape()
    page.button(f"Group by: {args.group_by}")
    search_charts(page, args.charts)


def run_charts(page: Page, args: argparse.Namespace) -> None:
    """From the runs table: the newest top-level run named PREFIX..., its "Model metrics" tab, the charts filtered."""
    page.matching_runs()  # the runs table has answered
    page.step(f"run whose name starts with {args.run_name!r}")
    # The table lists the newest run first; nested runs stay folded under their parent's row.
    links = page.wait.until(lambda d: [a for a in d.find_elements(By.CSS_SELECTOR, "a[href*='/runs/']")
                                       if a.is_displayed() and a.text.strip().startswith(args.run_name)],
                            f"a run named {args.run_name}...")
    page.step(f"open {links[0].text.strip()!r}")
    links[0].click()
    page.wait.until(lambda d: "/runs/" in d.current_url, "the run's page")
    page.close_assistant()
    page.step("tab Model metrics")
    page.wait.until(lambda d: next((t for t in d.find_elements(By.CSS_SELECTOR, "[role=tab], a, button")
                                    if t.is_displayed() and t.text.strip() == "Model metrics"), False),
                    "the 'Model metrics' tab").click()
    page.wait.until(lambda d: "/model-metrics" in d.current_url, "the run's Model metrics tab")
    page.close_assistant()
    search_charts(page, args.charts)


def search_charts(page: Page, charts: str) -> None:
    if charts:
        page.step(f"Search metric charts: {charts}")
        search = page.css("input[placeholder='Search metric charts']")
        search.send_keys(charts)
        time.sleep(2)


def wait_for_charts(page: Page) -> None:
    """Until every chart card in view has drawn its plot (a card still loading shows a spinner)."""
    page.step("wait for the charts")
    cards = "[data-testid='experiment-view-compare-runs-card']"
    page.wait.until(lambda d: d.find_elements(By.CSS_SELECTOR, f"{cards} .js-plotly-plot"), "a rendered chart")
    page.wait.until(lambda d: d.execute_script(
        "const h = window.innerHeight;"
        "const cs = [...document.querySelectorAll(arguments[0])].filter(c => {"
        "  const r = c.getBoundingClientRect(); return r.height > 0 && r.top < h && r.bottom > 0; });"
        "return cs.length > 0 && cs.every(c => c.querySelector('.js-plotly-plot'))", cards),
        "every chart in view drawn")
    time.sleep(4)


def widen_cards(page: Page, columns: int) -> None:
    """Drags the first chart card's resize handle to the right (the grid snaps it to whole columns)."""
    d = page.d
    grid = d.find_element(By.CSS_SELECTOR, "[data-testid='draggable-chart-cards-grid']")
    cards = d.find_elements(By.CSS_SELECTOR, "[data-testid='experiment-view-compare-runs-card']")
    if not cards:
        return
    width = cards[0].size["width"]
    handle = d.find_element(By.CSS_SELECTOR, "[data-testid='draggable-card-resize-handle']")
    d.execute_script("arguments[0].scrollIntoView({block: 'center'})", handle)
    step = width * (columns - 1) // 2  # two moves: the grid follows the pointer while dragging
    ActionChains(d).click_and_hold(handle).pause(0.3).move_by_offset(step, 0).pause(0.3) \
        .move_by_offset(width * (columns - 1) - step, 0).pause(0.3).release().perform()
    time.sleep(1)
    # back to the top of the charts (scrolling the handle into view moved the chart area)
    d.execute_script("for (let e = arguments[0]; e; e = e.parentElement) e.scrollTop = 0", grid)


def park_mouse(page: Page) -> None:
    """Moves the pointer onto the page title ("Runs", or the run's name), away from the charts (a
    hovered chart shows a tooltip and fades the other groups' lines and bands)."""
    title = page.d.find_element(By.XPATH, "//h2 | //*[normalize-space(text())='Runs'][not(self::a)]")
    ActionChains(page.d).move_to_element(title).perform()


def save_view(page: Page, name: str) -> str:
    """Views -> Save as new view -> NAME -> Save; returns the link the dialog then shows."""
    d = page.d
    page.css("[data-testid='saved-views-trigger']").click()
    page.by_text("Save as new view").click()
    page.css("[role=dialog] input").send_keys(name)
    find_link = ("const i = [...document.querySelectorAll('[role=dialog] input')]"
                 ".find(i => i.value.includes('viewStateShareKey=')); return i ? i.value : false")
    for _ in range(3):  # the first click on Save is sometimes lost while the dialog re-renders
        save = d.find_elements(By.CSS_SELECTOR, "[data-testid='save-view-save-button']")
        if save:
            save[0].click()
        try:
            return WebDriverWait(d, 10).until(lambda d: d.execute_script(find_link))
        except TimeoutException:
            continue
    raise TimeoutException("the saved view's link")


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    try:
        url = run(args)
    except (TimeoutException, NoSuchElementException) as error:
        print(f"failed: {getattr(error, 'msg', None) or error}", file=sys.stderr)
        return 1
    print("url:", url)
    return 0


if __name__ == "__main__":
    sys.exit(main())
