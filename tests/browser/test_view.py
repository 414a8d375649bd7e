#!/usr/bin/env python3
"""mneu view in a real browser: Debian's chromium, headless, driven by chromedriver over WebDriver (plain
HTTP, Python's standard library only).

It makes a small edit of the shipped model: `mneu extract` (source.ply), a copy with a sphere added
beside the object (edit_add.ply, written here), and `mneu --run-dir RUN edit` at toy sizes (the edited
model and RUN/index.html, the static report); with --demo, a toy `mneu demo` instead (slower: four edits
and their metrics). Then it starts `mneu view MODEL EDITED --mesh source.ply --mesh edit_add.ply` and
checks from the page (its test hook window.mneuView, and clicks on its controls):
  - every mesh layer holds the PLY's vertex count;
  - a screenshot of the mesh view equals mneu's rasterizer (POST /api/raster, extract/raster.hpp) from
    the camera the page reports, within a tolerance: the cameras agree;
  - toggling layers: all off -> black, the edit alone -> the edited mesh's reference, the difference
    layer -> the changed vertices in the label colours (the added sphere in the 'added' green);
  - "Render this view" gives one image per model of the requested size; a request over the size cap
    shows an error in the page and the server goes on;
  - the report from file://: the same mesh counts, the embedded renders at their size, and the same
    screenshot comparison;
  - SIGINT stops the server with exit 0.
Usage: tests/browser/test_view.py [--mneu build/bin/mneu] [--demo] [--keep DIR]
"""
import argparse
import base64
import json
import os
import re
import shutil
import signal
import socket
import struct
import subprocess
import sys
import tempfile
import time
import urllib.request
import zlib

CHROME_ARGS = ['--headless', '--no-sandbox', '--disable-gpu', '--disable-quic', '--no-first-run',
               '--disable-background-networking', '--disable-component-update', '--disable-sync',
               '--force-device-scale-factor=1', '--force-color-profile=srgb', '--window-size=1280,800']
VIEW_W, VIEW_H = 320, 240
failures = []


def check(cond, what):
    print(('ok   ' if cond else 'FAIL ') + what, flush=True)
    if not cond:
        failures.append(what)


def free_port():
    s = socket.socket()
    s.bind(('127.0.0.1', 0))
    p = s.getsockname()[1]
    s.close()
    return p


def http(method, url, body=None, timeout=330):
    data = None if body is None else json.dumps(body).encode()
    req = urllib.request.Request(url, data=data, method=method, headers={'Content-Type': 'application/json'})
    with urllib.request.urlopen(req, timeout=timeout) as r:
        return r.read()


# ---- PNG (8-bit RGB/RGBA, not interlaced: what chromium and mneu write) -----------------------------

def decode_png(b):
    assert b[:8] == b'\x89PNG\r\n\x1a\n', 'not a PNG'
    pos, idat, w = 8, b'', 0
    while pos < len(b):
        n, kind = struct.unpack('>I4s', b[pos:pos + 8])
        chunk = b[pos + 8:pos + 8 + n]
        if kind == b'IHDR':
            w, h, depth, ctype, _, _, interlace = struct.unpack('>IIBBBBB', chunk)
            assert depth == 8 and ctype in (2, 6) and interlace == 0, 'unsupported PNG'
            ch = 3 if ctype == 2 else 4
        elif kind == b'IDAT':
            idat += chunk
        pos += 12 + n
    raw, stride = zlib.decompress(idat), w * ch
    rows, prev = [], bytearray(stride)
    for y in range(h):
        f, line = raw[y * (stride + 1)], bytearray(raw[y * (stride + 1) + 1:(y + 1) * (stride + 1)])
        for i in range(stride):
            a = line[i - ch] if i >= ch else 0
            up, c = prev[i], prev[i - ch] if i >= ch else 0
            if f == 1: line[i] = (line[i] + a) & 255
            elif f == 2: line[i] = (line[i] + up) & 255
            elif f == 3: line[i] = (line[i] + (a + up) // 2) & 255
            elif f == 4:
                p = a + up - c
                pa, pb, pc = abs(p - a), abs(p - up), abs(p - c)
                line[i] = (line[i] + (a if pa <= pb and pa <= pc else up if pb <= pc else c)) & 255
        rows.append(bytes(line))
        prev = line
    rgb = bytearray()
    for r in rows:
        for x in range(w):
            rgb += r[x * ch:x * ch + 3]
    return w, h, bytes(rgb)


def compare(shot, ref):
    """Mean absolute difference per channel and the fraction of pixels differing by more than 24 levels."""
    (w1, h1, a), (w2, h2, b) = shot, ref
    assert (w1, h1) == (w2, h2), 'sizes differ: %dx%d vs %dx%d' % (w1, h1, w2, h2)
    total, bad = 0, 0
    for i in range(0, len(a), 3):
        d = max(abs(a[i] - b[i]), abs(a[i + 1] - b[i + 1]), abs(a[i + 2] - b[i + 2]))
        total += abs(a[i] - b[i]) + abs(a[i + 1] - b[i + 1]) + abs(a[i + 2] - b[i + 2])
        bad += d > 24
    return total / len(a), bad / (w1 * h1)


def covered(img):
    _, _, a = img
    return sum(1 for i in range(0, len(a), 3) if a[i] + a[i + 1] + a[i + 2] > 15)


def ply_vertex_count(path):
    with open(path, 'rb') as f:
        head = f.read(4096).split(b'end_header')[0].decode('latin-1')
    return int(re.search(r'element vertex (\d+)', head).group(1))


# ---- WebDriver ----------------------------------------------------------------------------------------

class Browser:
    def __init__(self):
        self.port = free_port()
        self.driver = subprocess.Popen(['chromedriver', '--port=%d' % self.port], stdout=subprocess.DEVNULL,
                                       stderr=subprocess.DEVNULL)
        self.base = 'http://127.0.0.1:%d' % self.port
        for _ in range(100):
            try:
                self.call('GET', '/status')
                break
            except OSError:
                time.sleep(0.1)
        self.profile = tempfile.mkdtemp(prefix='mneu-chromium-')
        caps = {'capabilities': {'alwaysMatch': {'browserName': 'chrome', 'goog:chromeOptions': {
            'binary': '/usr/bin/chromium', 'args': CHROME_ARGS + ['--user-data-dir=' + self.profile]}}}}
        self.sid = self.call('POST', '/session', caps)['sessionId']
        self.call('POST', self.s('/timeouts'), {'script': 300000, 'pageLoad': 60000})

    def s(self, path):
        return '/session/%s%s' % (self.sid, path)

    def call(self, method, path, body=None):
        out = json.loads(http(method, self.base + path, body if body is not None else ({} if method == 'POST' else None)))
        return out['value']

    def go(self, url):
        self.call('POST', self.s('/url'), {'url': url})

    def js(self, script, *args):
        """Runs an async function body; `done(value)` returns; a rejected promise fails the call."""
        wrapped = ('const done = arguments[arguments.length - 1];'
                   '(async () => { %s })().then((v) => done({ok: v === undefined ? null : v}),'
                   ' (e) => done({error: String(e && e.stack || e)}));' % script)
        r = self.call('POST', self.s('/execute/async'), {'script': wrapped, 'args': list(args)})
        if 'error' in r:
            raise RuntimeError(r['error'])
        return r['ok']

    def element(self, css):
        r = self.call('POST', self.s('/element'), {'using': 'css selector', 'value': css})
        return list(r.values())[0]

    def click(self, css):
        self.call('POST', self.s('/element/%s/click' % self.element(css)))

    def shot(self, css='#view'):
        return decode_png(base64.b64decode(self.call('GET', self.s('/element/%s/screenshot' % self.element(css)))))

    def window_png(self):
        return base64.b64decode(self.call('GET', self.s('/screenshot')))

    def close(self):
        try:
            self.call('DELETE', self.s(''))
        finally:
            self.driver.terminate()
            self.driver.wait(10)
            shutil.rmtree(self.profile, ignore_errors=True)


# ---- the checks -------------------------------------------------------------------------------------------

def reference(server, mesh, camera):
    return decode_png(http('POST', server + '/api/raster', {'mesh': mesh, 'camera': camera}))


def layer(layers, kind, mesh):
    return next(l for l in layers if l['kind'] == kind and l.get('mesh') == mesh)


def show_only(b, ids, all_ids):
    for i in all_ids:
        b.js('await window.mneuView.setLayer(%d, %s);' % (i, 'true' if i in ids else 'false'))


def screenshot_matches(b, server, mesh, what):
    cam = b.js('return await window.mneuView.camera();')
    check(cam['width'] == VIEW_W and cam['height'] == VIEW_H, what + ': the camera is the view size')
    shot, ref = b.shot(), reference(server, mesh, cam)
    mean, bad = compare(shot, ref)
    check(covered(ref) > 0.05 * VIEW_W * VIEW_H, what + ': the mesh fills part of the view (%d pixels)' % covered(ref))
    check(mean < 2.0 and bad < 0.01,
          what + ': screenshot vs rasterizer: mean |diff| %.3f levels, %.2f%% pixels off by > 24' % (mean, 100 * bad))
    return shot


PLY_TYPES = {'char': 'b', 'uchar': 'B', 'short': 'h', 'ushort': 'H', 'int': 'i', 'uint': 'I', 'float': 'f', 'double': 'd'}


def octasphere(levels):
    """Unit sphere: an octahedron whose faces are split in four `levels` times."""
    sv = [(1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1)]
    sf = [(0, 2, 4), (2, 1, 4), (1, 3, 4), (3, 0, 4), (2, 0, 5), (1, 2, 5), (3, 1, 5), (0, 3, 5)]
    for _ in range(levels):
        mid, split = {}, []

        def m(a, b):
            k = (min(a, b), max(a, b))
            if k not in mid:
                p = [sv[a][j] + sv[b][j] for j in range(3)]
                n = sum(x * x for x in p) ** 0.5
                sv.append(tuple(x / n for x in p))
                mid[k] = len(sv) - 1
            return mid[k]
        for a, b, c in sf:
            ab, bc, ca = m(a, b), m(b, c), m(c, a)
            split += [(a, ab, ca), (ab, b, bc), (ca, bc, c), (ab, bc, ca)]
        sf = split
    return sv, sf


def add_sphere(src, dst, radius=0.07, gap=0.12, rgb=(40, 200, 60)):
    """Copies a binary little-endian PLY as mneu writes it (vertex properties, then faces as uchar-int
    lists, comments kept) and adds a separate sphere above its highest vertex: an edit that adds."""
    data = open(src, 'rb').read()
    end = data.index(b'end_header\n') + len(b'end_header\n')
    lines = data[:end].decode('latin-1').splitlines()
    props, nv, nf, element = [], 0, 0, None
    for l in lines:
        w = l.split()
        if w[:2] == ['element', 'vertex']:
            nv, element = int(w[2]), 'vertex'
        elif w[:2] == ['element', 'face']:
            nf, element = int(w[2]), 'face'
        elif w and w[0] == 'property' and element == 'vertex':
            props.append((w[2], PLY_TYPES[w[1]]))
    vfmt = '<' + ''.join(t for _, t in props)
    vsize = struct.calcsize(vfmt)
    verts = [list(struct.unpack_from(vfmt, data, end + i * vsize)) for i in range(nv)]
    faces, pos = [], end + nv * vsize
    for _ in range(nf):
        faces.append(struct.unpack_from('<B3i', data, pos)[1:])
        pos += 13
    names = [n for n, _ in props]
    ix, iy, iz = names.index('x'), names.index('y'), names.index('z')
    top = max(verts, key=lambda v: v[iz])
    centre = (top[ix], top[iy], top[iz] + gap + radius)
    sv, sf = octasphere(2)
    for p in sv:
        v = [0] * len(props)
        for j, n in enumerate(('x', 'y', 'z')):
            v[names.index(n)] = centre[j] + radius * p[j]
        for j, n in enumerate(('red', 'green', 'blue')):
            v[names.index(n)] = rgb[j]
        if 'alpha' in names:
            v[names.index('alpha')] = 255
        verts.append(v)
    faces += [tuple(i + nv for i in f) for f in sf]
    head = '\n'.join(('element vertex %d' % len(verts)) if l.startswith('element vertex') else
                     ('element face %d' % len(faces)) if l.startswith('element face') else l for l in lines) + '\n'
    out = bytearray(head.encode('latin-1'))
    for v in verts:
        out += struct.pack(vfmt, *v)
    for f in faces:
        out += struct.pack('<B3i', 3, *f)
    open(dst, 'wb').write(bytes(out))


WAIT_RENDERS = """for (;;) {
  const r = await window.mneuView.renders();
  if (r.length === %d && r.every((x) => x.state === 'error' || (%s))) return r;
  await new Promise((ok) => setTimeout(ok, 150));
}"""
LOADED = "x.state === 'done' && x.complete && x.naturalWidth > 0"


def wait_renders(b, n, ready=LOADED):
    return b.js(WAIT_RENDERS % (n, ready))


def set_render_width(b, w):
    b.js("const s = document.getElementById('render-size');"
         "if (![...s.options].some((o) => o.value === '%d')) s.append(new Option('%d', '%d'));"
         "s.value = '%d'; s.dispatchEvent(new Event('change'));" % (w, w, w, w))


def check_layers(b, meshes, what):
    layers = b.js('return await window.mneuView.layers();')
    for i, path in enumerate(meshes):
        l = layer(layers, 'mesh', i)
        check(l['vertices'] == ply_vertex_count(path),
              '%s layer %s: %d vertices, as the PLY' % (what, os.path.basename(path), l['vertices']))
    return layers


def check_toggles(b, server, layers, setup, out):
    ids = [l['id'] for l in layers]
    src, edit, diff = layer(layers, 'mesh', 0)['id'], layer(layers, 'mesh', 1)['id'], layer(layers, 'diff', 1)['id']
    b.click('#layer-%d' % src)
    state = b.js('return await window.mneuView.layers();')
    check(not any(l['objectVisible'] for l in state), 'unticking the source leaves nothing drawn')
    check(covered(b.shot()) == 0, 'and the view is black')
    b.click('#layer-%d' % edit)
    check([l['id'] for l in b.js('return await window.mneuView.layers();') if l['visible']] == [edit],
          'ticking the edit shows it alone')
    centre = b.js('return await window.mneuView.changedCentre(1);')
    check(centre is not None, 'the edit changed vertices')
    c = centre or [0, 0, 0]
    b.js('await window.mneuView.lookAt([%f, %f, %f], [%f, %f, %f], 0.9);' % (
        c[0] + 1.6, c[1] - 1.1, c[2] + 0.9, c[0], c[1], c[2]))
    screenshot_matches(b, server, 1, os.path.basename(setup['meshes'][1]))
    show_only(b, [diff], ids)
    _, _, a = b.shot()
    px = [(a[i], a[i + 1], a[i + 2]) for i in range(0, len(a), 3)]
    labelled = sum(1 for p in px if max(p) - min(p) > 80)
    green = sum(1 for r, g, bl in px if g > 60 and g > 2 * r and g > 2 * bl)
    grey = sum(1 for p in px if max(p) > 30 and max(p) - min(p) < 8)
    check(labelled > 100 and grey > 1000,
          'the difference layer: %d pixels in label colours, %d grey (unchanged)' % (labelled, grey))
    if setup['added']:
        check(green > 50, 'the added sphere in the added colour (%d pixels)' % green)
    with open(os.path.join(out, 'view_difference.png'), 'wb') as f:
        f.write(b.window_png())


def check_renders(b, setup, out):
    n = len(setup['models'])
    set_render_width(b, 128)  # the view's aspect: 128 x 96
    t0 = time.time()
    b.click('#render-btn')
    for r in wait_renders(b, n):
        check(r['state'] == 'done' and (r['naturalWidth'], r['naturalHeight']) == (128, 96),
              'render of model %d: %s, %dx%d (asked 128x96)' % (r['model'], r['state'], r['naturalWidth'], r['naturalHeight']))
    print('     %d renders of 128x96 in %.1f s' % (n, time.time() - t0))
    with open(os.path.join(out, 'view_render.png'), 'wb') as f:
        f.write(b.window_png())
    # Over the cap: the page shows the server's error; the server renders again afterwards.
    set_render_width(b, 99999)
    b.click('#render-btn')
    bad = wait_renders(b, n, "x.state === 'done'")
    check(all(r['state'] == 'error' and 'width' in (r['error'] or '') for r in bad),
          'a render over the size cap shows the error: ' + str(bad[0]['error']))
    check('render failed' in b.js('return window.mneuView.status();'), 'and the page status says so')
    set_render_width(b, 32)
    b.click('#render-btn')
    check(all(r['state'] == 'done' for r in wait_renders(b, n)), 'the server renders again after the refused request')


def test_server(b, mneu, setup, out):
    meshes = setup['meshes']
    proc = subprocess.Popen([mneu, 'view'] + setup['models'] + ['--mesh', meshes[0], '--mesh', meshes[1], '--port', '0'],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    line = proc.stdout.readline()
    m = re.search(r'http://127\.0\.0\.1:(\d+)/', line)
    check(m is not None, 'mneu view prints its URL: ' + line.strip())
    if not m:
        proc.kill()
        return
    server = 'http://127.0.0.1:%s' % m.group(1)
    try:
        b.go(server + '/')
        check(b.js('return await window.mneuView.ready;') is True, 'the page loads its scene')
        check(b.js('return await window.mneuView.mode();') == 'server', 'served mode')
        layers = check_layers(b, meshes, 'served')
        check(any(l['kind'] == 'diff' for l in layers), 'the edit has a difference layer')
        check([l['visible'] for l in layers] == [l['id'] == 1 for l in layers], 'only the source is shown at first')
        b.js('await window.mneuView.setViewSize(%d, %d);' % (VIEW_W, VIEW_H))
        b.js('await window.mneuView.lookAt([1.9, -1.3, 1.2], [0, 0, 0.05], 0.9);')
        screenshot_matches(b, server, 0, 'source')
        check_toggles(b, server, layers, setup, out)
        check_renders(b, setup, out)
        test_report(b, server, setup)
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            rest, _ = proc.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
            rest, _ = proc.communicate()
        check(proc.returncode == 0 and 'mneu view: stopped' in rest, 'SIGINT stops mneu view, exit %s' % proc.returncode)


def test_report(b, server, setup):
    report = setup['report']
    b.go('file://' + os.path.abspath(report))
    check(b.js('return await window.mneuView.ready;') is True, 'report: the page loads from file://')
    check(b.js('return await window.mneuView.mode();') == 'report', 'report mode')
    check_layers(b, setup['report_meshes'], 'report')
    images = b.js('return await window.mneuView.images();')
    for name in setup['report_images']:
        im = next((x for x in images if x['name'] == name), None)
        w, h, _ = decode_png(open(os.path.join(os.path.dirname(report), name), 'rb').read())
        check(im is not None and im['complete'] and (im['naturalWidth'], im['naturalHeight']) == (w, h),
              'report image %s at %dx%d' % (name, w, h))
    b.js('await window.mneuView.setViewSize(%d, %d);' % (VIEW_W, VIEW_H))
    b.js('await window.mneuView.lookAt([1.9, -1.3, 1.2], [0, 0, 0.05], 0.9);')
    screenshot_matches(b, server, 0, 'report source')  # the server holds the same source.ply as mesh 0
    b.click('#layer-1')
    check(covered(b.shot()) == 0, 'report: unticking the source leaves the view black')


def run(cmd, what):
    t0 = time.time()
    r = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    check(r.returncode == 0, '%s (%.0f s)' % (what, time.time() - t0))
    if r.returncode != 0:
        print(r.stdout)
    return r.returncode == 0


def make_edit(mneu, out):
    model = os.path.abspath('tests/data/models/scene_small.safetensors')
    src, dst, rd = os.path.join(out, 'source.ply'), os.path.join(out, 'edit_add.ply'), os.path.join(out, 'run')
    if not run([mneu, 'extract', model, '-o', src, '--res', '40', '--colors', '--views', '4', '--force', '-q'],
               'mneu extract: source.ply'):
        return None
    add_sphere(src, dst)
    if not run([mneu, '--run-dir', rd, 'edit', model, '--source', src, '--target', dst, '-o', 'edited.safetensors',
                '--depths', '4', '--iters', '2', '--metrics', 'm.json', '--metrics-views', '1', '--metrics-size', '16',
                '--force'], 'mneu --run-dir edit writes the edited model and index.html'):
        return None
    return {'models': [model, os.path.join(rd, 'edited.safetensors')], 'meshes': [src, dst], 'added': True,
            'report': os.path.join(rd, 'index.html'), 'report_meshes': [src, dst],
            'report_images': ['render_before.png', 'render_after.png']}


def make_demo(mneu, out):
    demo = os.path.join(out, 'demo')
    if not run([mneu, 'demo', '-o', demo, '--force', '--res', '32', '--size', '48', '--views', '4', '--depths', '5',
                '--iters', '2', '--color-iters', '2', '-q'], 'a toy mneu demo writes index.html'):
        return None
    edits = [e['name'] for e in json.load(open(os.path.join(demo, 'metrics.json')))['edits']]
    return {'models': [os.path.abspath('tests/data/models/scene_small.safetensors'), os.path.join(demo, 'edit_add.safetensors')],
            'meshes': [os.path.join(demo, 'source.ply'), os.path.join(demo, 'edit_add.ply')], 'added': False,
            'report': os.path.join(demo, 'index.html'),
            'report_meshes': [os.path.join(demo, 'source.ply')] + [os.path.join(demo, 'edit_%s.ply' % e) for e in edits],
            'report_images': ['render_%s_%s.png' % (e, w) for e in edits for w in ('before', 'after')] + ['summary.png']}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument('--mneu', default='build/bin/mneu')
    ap.add_argument('--demo', action='store_true', help='a toy mneu demo and its report instead of one edit')
    ap.add_argument('--keep', help='keep the inputs, reports and screenshots in this directory')
    a = ap.parse_args()
    mneu = os.path.abspath(a.mneu)
    out = os.path.abspath(a.keep) if a.keep else tempfile.mkdtemp(prefix='mneu-browser-')
    os.makedirs(out, exist_ok=True)
    t0 = time.time()
    setup = make_demo(mneu, out) if a.demo else make_edit(mneu, out)
    if setup is None:
        return 1
    b = Browser()
    try:
        test_server(b, mneu, setup, out)
    finally:
        b.close()
    keep = a.keep or failures
    print('browser tests: %d failed, %.0f s%s' % (len(failures), time.time() - t0, '; inputs and screenshots in ' + out if keep else ''))
    if not keep:
        shutil.rmtree(out, ignore_errors=True)
    return 1 if failures else 0


if __name__ == '__main__':
    sys.exit(main())
