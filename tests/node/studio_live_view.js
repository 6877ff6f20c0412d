// Foxglove Studio 1.48 (../shared/tools/foxglove-viewer) on a live view, read back from its DOM:
// loads URL, waits until every TOPIC is listed with a message count, takes OUT.png, then opens the
// Problems tab and prints one JSON line: {topics: {topic: {count, text}}, problems, consoleProblems, ...}.
//
//   NODE_PATH=VIEWER/host/node_modules node tests/node/studio_live_view.js URL OUT.png TIMEOUT_MS TOPIC...
const puppeteer = require("puppeteer-core");

(async () => {
  const [url, out, timeoutMs, ...topics] = process.argv.slice(2);
  const browser = await puppeteer.launch({
    executablePath: process.env.CHROMIUM || "/usr/bin/chromium",
    headless: true,
    args: ["--no-sandbox", "--disable-gpu", "--use-gl=swiftshader", "--enable-unsafe-swiftshader",
           "--window-size=1400,900", "--disable-dev-shm-usage"],
    defaultViewport: { width: 1400, height: 900 },
    protocolTimeout: 300000,
  });
  const consoleProblems = [];
  const page = await browser.newPage();
  page.on("console", (m) => { if (/problem/i.test(m.text())) consoleProblems.push(m.text().slice(0, 500)); });
  page.on("pageerror", (e) => consoleProblems.push(`pageerror: ${e.message}`.slice(0, 500)));
  await page.goto(url, { waitUntil: "load", timeout: 180000 });
  // The sidebar's topic list: one row per topic, its name, schema, message count and rate.
  const rows = () => page.evaluate((names) => {
    const found = {};
    for (const el of document.querySelectorAll("div,span,p")) {
      const name = el.textContent.trim();
      if (el.children.length === 0 && names.includes(name) && !(name in found)) {
        let row = el;
        while (row.parentElement && row.innerText.split("\n").length < 4) row = row.parentElement;
        const text = row.innerText.trim();
        const count = (text.split("\n").map((s) => s.trim()).find((s) => /^\d+$/.test(s)) || "0");
        found[name] = { count: Number(count), text };
      }
    }
    return found;
  }, topics);
  const end = Date.now() + Number(timeoutMs);
  let listed = {};
  for (;;) {
    listed = await rows();
    const done = topics.every((t) => t in listed) && ["/camera/image/compressed", "/rams/annotations"]
      .filter((t) => topics.includes(t)).every((t) => listed[t].count >= 3);
    if (done || Date.now() > end) break;
    await new Promise((r) => setTimeout(r, 1000));
  }
  await page.screenshot({ path: out });
  const tab = await page.evaluateHandle(() => [...document.querySelectorAll("button,[role=tab]")]
    .find((e) => e.textContent.trim().startsWith("Problems")));
  let problems = null;
  if (tab && (await tab.evaluate((e) => !!e))) {
    await tab.click();
    await new Promise((r) => setTimeout(r, 1500));
    problems = await page.evaluate(() => {
      const panel = [...document.querySelectorAll("[role=tabpanel]")].find((p) => p.offsetParent !== null);
      return (panel || document.body).innerText;
    });
  }
  console.log(JSON.stringify({ topics: listed, problems, consoleProblems, title: await page.title() }));
  await browser.close();
})().catch((e) => { console.error(e); process.exit(1); });
