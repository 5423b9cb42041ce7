// Load glTF files with three.js (GLTFLoader) in headless Chromium; print one JSON report per file (page.html's
// window.inspect). Usage: node run.js CHROMIUM FILE [FILE ...]
const fs = require("fs");
const http = require("http");
const os = require("os");
const path = require("path");
const puppeteer = require("puppeteer-core");

const [chromium, ...files] = process.argv.slice(2);
const three = path.join(__dirname, "node_modules", "three");
const types = { ".html": "text/html", ".js": "text/javascript", ".glb": "model/gltf-binary" };

const server = http.createServer((req, res) => {
  const url = decodeURIComponent(req.url.split("?")[0]);
  let file = null;
  if (url === "/favicon.ico") {
    res.writeHead(204).end();
    return;
  }
  if (url === "/") file = path.join(__dirname, "page.html");
  else if (url.startsWith("/three/")) file = path.join(three, path.normalize(url.slice("/three/".length)));
  else if (url.startsWith("/files/")) file = files[Number(url.slice("/files/".length))];
  if (!file || !fs.existsSync(file)) {
    res.writeHead(404).end();
    return;
  }
  res.writeHead(200, { "Content-Type": types[path.extname(file)] || "application/octet-stream" });
  fs.createReadStream(file).pipe(res);
});

(async () => {
  await new Promise((resolve) => server.listen(0, "127.0.0.1", resolve));
  const profile = fs.mkdtempSync(path.join(os.tmpdir(), "voxelize-chromium-"));
  const browser = await puppeteer.launch({
    executablePath: chromium,
    headless: true,
    args: ["--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--disable-quic",
           "--no-first-run", "--disable-background-networking", "--disable-component-update", "--disable-sync",
           `--user-data-dir=${profile}`],
  });
  try {
    const page = await browser.newPage();
    const errors = [];
    page.on("pageerror", (err) => errors.push(String(err)));
    page.on("console", (msg) => { if (msg.type() === "error") errors.push(msg.text()); });
    await page.goto(`http://127.0.0.1:${server.address().port}/`);
    await page.waitForFunction("window.ready === true", { timeout: 60000 });
    const out = [];
    for (let i = 0; i < files.length; i++) {
      const report = await page.evaluate((url) => window.inspect(url), `/files/${i}`);
      out.push({ file: files[i], ...report, errors: errors.splice(0) });
      if (process.env.VOXELIZE_THREEJS_SHOTS) {  // the frame, to look at: <dir>/<i>.png
        await (await page.$("canvas")).screenshot({ path: path.join(process.env.VOXELIZE_THREEJS_SHOTS, `${i}.png`) });
      }
    }
    process.stdout.write(JSON.stringify(out) + "\n");
  } finally {
    await browser.close();
    server.close();
    fs.rmSync(profile, { recursive: true, force: true });
  }
})().catch((err) => {
  console.error(String(err && err.stack || err));
  process.exit(1);
});
