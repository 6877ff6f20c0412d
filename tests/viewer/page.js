// Opens one viewer URL in headless Chromium and prints what a test asserts on, as one JSON object:
// the page's console (every "Player problem" the viewer logs), the page's text once every `waitFor`
// string shows (or `timeoutMs` passes), then after `clicks` (an element's own text, or "css:SELECTOR")
// the page's text and each panel's text again, and a screenshot.
// usage: node page.js '{"url": ..., "out": "shot.png", "waitFor": [...], "clicks": [...], "timeoutMs": 60000}'
// Run with NODE_PATH pointing at the viewer's host/node_modules (puppeteer-core).
const puppeteer = require("puppeteer-core");

const sleep = (ms) => new Promise((r) => setTimeout(r, ms));

async function click(page, what) {
  // "css:SELECTOR", or the innermost element whose own text is `what` (tabs and buttons are spans in spans)
  return page.evaluate((t) => {
    const el = t.startsWith("css:")
      ? document.querySelector(t.slice(4))
      : [...document.querySelectorAll("button,[role=tab],span,div,p")].find(
        (e) => e.textContent.trim() === t && e.children.length === 0,
      );
    if (el) el.click();
    return Boolean(el);
  }, what);
}

async function pageState(page) {
  return page.evaluate(() => ({
    text: document.body.innerText,
    panels: [...document.querySelectorAll(".mosaic-window")].map((w) => w.innerText),
  }));
}

(async () => {
  const opts = JSON.parse(process.argv[2]);
  const logs = [];
  const t0 = Date.now();
  const browser = await puppeteer.launch({
    executablePath: process.env.CHROMIUM || "/usr/bin/chromium",
    headless: true,
    args: ["--no-sandbox", "--disable-gpu", "--use-gl=swiftshader", "--enable-unsafe-swiftshader",
      "--window-size=1400,900", "--disable-dev-shm-usage"],
    defaultViewport: { width: 1400, height: 900 },
    protocolTimeout: 300000,
  });
  try {
    const page = await browser.newPage();
    page.on("console", async (m) => {
      let txt = m.text();
      if (txt.includes("[object Object]")) {
        try {
          const vals = await Promise.all(m.args().map((a) => a.evaluate((v) => {
            try { return typeof v === "object" ? JSON.stringify(v, (k, x) => (x instanceof Error ? String(x) : x)) : String(v); } catch (e) { return String(v); }
          })));
          txt = vals.join(" ");
        } catch (e) { /* the page went away */ }
      }
      logs.push(`[console.${m.type()}] ${txt}`);
    });
    page.on("pageerror", (e) => logs.push(`[pageerror] ${e.message}`));
    await page.goto(opts.url, { waitUntil: "load", timeout: 120000 });
    const deadline = t0 + (opts.timeoutMs || 60000);
    let state = await pageState(page);
    const missing = () => (opts.waitFor || []).filter((s) => !state.text.includes(s));
    while (missing().length && Date.now() < deadline) {
      await sleep(500);
      state = await pageState(page);
    }
    const before = { textBeforeClicks: state.text, missing: missing() };
    for (const t of opts.clicks || []) {
      logs.push(`[host] click ${t}: ${await click(page, t)}`);
    }
    await sleep(opts.settleMs || 0);
    state = await pageState(page);
    await page.screenshot({ path: opts.out });
    console.log(JSON.stringify({ ...state, ...before, logs, elapsedMs: Date.now() - t0 }));
  } finally {
    await browser.close();
  }
})().catch((e) => { console.error(e); process.exit(1); });
