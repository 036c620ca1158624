// Run a script under real MicroPython (the WebAssembly port, npm @micropython/micropython-webassembly-pyscript)
// with the project's hal/ and firmware/ in its file system.
//
//   node tools/mp/run_micropython.mjs --root REPO --script FILE [--modules DIR] [--file HOST=MP]... [--heap BYTES]
//
// --modules DIR: copy hal/ and firmware/ from DIR (e.g. a folder of .mpy files from mpy-cross) instead of REPO.
// --file HOST=MP: also copy the host file HOST to the MicroPython path MP.
// stdout/stderr of MicroPython go to ours; an uncaught Python exception exits with code 1.
//
// A line `#--- top level` splits the script into parts, run one after the other (one namespace):
// this port's gc.collect() frees nothing while Python code runs (WebAssembly keeps locals where a
// conservative scan cannot see them, so the port does not collect under running code); between
// parts no Python code is running, and a part's first gc.collect() frees the garbage of the ones
// before it. A heap figure after a part boundary is the live heap; within one part it counts every
// byte allocated since (garbage included).
import { loadMicroPython } from "@micropython/micropython-webassembly-pyscript";
import fs from "node:fs";
import path from "node:path";

const args = process.argv.slice(2);
const opt = { files: [] };
for (let i = 0; i < args.length; i += 2) {
  const [k, v] = [args[i], args[i + 1]];
  if (k === "--root") opt.root = v;
  else if (k === "--script") opt.script = v;
  else if (k === "--modules") opt.modules = v;
  else if (k === "--heap") opt.heap = Number(v);
  else if (k === "--file") opt.files.push(v);
  else { console.error(`run_micropython: unknown option ${k}`); process.exit(2); }
}
const mp = await loadMicroPython({
  heapsize: opt.heap || 8 * 1024 * 1024,
  stdout: (line) => process.stdout.write(line + "\n"),
  stderr: (line) => process.stderr.write(line + "\n"),
});

function mkdirs(p) {
  let cur = "";
  for (const part of p.split("/").filter(Boolean)) {
    cur += "/" + part;
    try { mp.FS.mkdir(cur); } catch (e) { /* exists */ }
  }
}
const src = opt.modules || opt.root;
for (const pkg of ["hal", "firmware"]) {
  const dir = path.join(src, pkg);
  mkdirs("/" + pkg);
  for (const f of fs.readdirSync(dir)) {
    if (f.endsWith(".py") || f.endsWith(".mpy")) mp.FS.writeFile(`/${pkg}/${f}`, fs.readFileSync(path.join(dir, f)));
  }
}
for (const spec of opt.files) {
  const eq = spec.indexOf("=");
  const [host, target] = [spec.slice(0, eq), spec.slice(eq + 1)];
  mkdirs(path.posix.dirname(target));
  mp.FS.writeFile(target, fs.readFileSync(host));
}
try {
  const parts = fs.readFileSync(opt.script, "utf8").split(/^#--- top level$/m);
  mp.runPython("import sys\nsys.path.insert(0, '/')\n" + parts[0]);
  for (const part of parts.slice(1)) mp.runPython(part);
} catch (e) {
  process.stderr.write(`MicroPython: ${e.message}\n`);
  process.exit(1);
}
