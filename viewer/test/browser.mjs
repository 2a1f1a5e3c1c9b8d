// Helpers of the viewer's browser tests: a fa serve child process on a free port, and Debian's
// Chromium through playwright-core (no browser download).
import { spawn } from 'node:child_process';
import { mkdtempSync, writeFileSync } from 'node:fs';
import os from 'node:os';
import path from 'node:path';
import { chromium } from 'playwright-core';

export const chromiumPath = process.env.FA_CHROMIUM || '/usr/bin/chromium';

/// Starts `fa serve MAP --listen 127.0.0.1:0` and resolves with {url, proc} once it prints its URL.
export function startServer(fa, map, extra = []) {
  return startServing(fa, ['serve', map, '-q', '--listen', '127.0.0.1:0', ...extra]);
}

/// Starts `fa ARGS...` (a command that serves: fa serve, fa explore --serve) and resolves with
/// {url, proc, stderr()} once it prints its URL.
export function startServing(fa, args) {
  return new Promise((resolve, reject) => {
    const proc = spawn(fa, args, { stdio: ['ignore', 'ignore', 'pipe'] });
    let err = '';
    const timer = setTimeout(() => { proc.kill(); reject(new Error(`fa ${args[0]} did not start:\n` + err)); }, 60000);
    proc.stderr.on('data', (d) => {
      err += d;
      const m = /at (http:\/\/\S+)/.exec(err);
      if (m) { clearTimeout(timer); resolve({ url: m[1], proc, stderr: () => err }); }
    });
    proc.on('exit', (code) => { clearTimeout(timer); reject(new Error(`fa ${args[0]} exited ${code}:\n${err}`)); });
  });
}

/// Debian's Chromium, software GL. `nice`: run it (and its GPU and renderer processes) that
/// much below this process's CPU priority; `idle`: under SCHED_IDLE instead, so it only gets
/// the CPU nothing else wants (the benchmarks: the browsers stand for the operators' own
/// machines).
export async function launch({ nice = 0, idle = false } = {}) {
  let executablePath = chromiumPath;
  if (nice > 0 || idle) {
    executablePath = path.join(mkdtempSync(path.join(os.tmpdir(), 'fa-chromium-')), 'chromium');
    const wrap = idle ? 'chrt --idle 0' : `nice -n ${nice}`;
    writeFileSync(executablePath, `#!/bin/sh\nexec ${wrap} ${chromiumPath} "$@"\n`, { mode: 0o755 });
  }
  return chromium.launch({ executablePath, args: ['--use-gl=swiftshader', '--enable-unsafe-swiftshader', '--ignore-gpu-blocklist'] });
}
