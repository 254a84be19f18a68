// The report's plots: each figure's data is in the page (#figures), drawn on
// its canvas. Drag: zoom to the box; wheel: zoom the x axis at the cursor;
// shift-drag: pan; double-click: the whole plot again; CSV: the plot's data.
// No network: everything the page needs is in it.
(function () {
  const started = performance.now();
  const figures = JSON.parse(document.getElementById('figures').textContent);
  const COLORS = ['#1f77b4', '#d62728', '#2ca02c', '#9467bd', '#ff7f0e', '#17becf'];

  function ticks(lo, hi, n) {
    const span = hi - lo || Math.abs(hi) || 1;
    const raw = span / n;
    const mag = Math.pow(10, Math.floor(Math.log10(raw)));
    const r = raw / mag;
    const step = (r < 1.5 ? 1 : r < 3 ? 2 : r < 7 ? 5 : 10) * mag;
    const out = [];
    for (let v = Math.ceil(lo / step) * step; v <= hi + step * 1e-9; v += step) {
      out.push(Math.abs(v) < step * 1e-9 ? 0 : v);
    }
    return out;
  }

  function label(v) {
    const a = Math.abs(v);
    if (a === 0) return '0';
    if (a >= 1e5 || a < 1e-3) return v.toExponential(1);
    return String(+v.toPrecision(4));
  }

  const yOf = (f, y) => (f.log_y ? (y > 0 ? Math.log10(y) : NaN) : y);

  function extent(f) {
    let x0 = Infinity, x1 = -Infinity, y0 = Infinity, y1 = -Infinity;
    for (const s of f.series) {
      for (let i = 0; i < s.x.length; i++) {
        const x = s.x[i], y = yOf(f, s.y[i]);
        if (!isFinite(x) || !isFinite(y)) continue;
        x0 = Math.min(x0, x); x1 = Math.max(x1, x);
        y0 = Math.min(y0, y); y1 = Math.max(y1, y);
      }
    }
    if (!isFinite(x0)) { x0 = 0; x1 = 1; y0 = 0; y1 = 1; }
    if (x0 === x1) { x0 -= 1; x1 += 1; }
    if (y0 === y1) { y0 -= 1; y1 += 1; }
    const pad = (y1 - y0) * 0.05;
    return [x0, x1, y0 - pad, y1 + pad];
  }

  function draw(canvas, f, view) {
    const g = canvas.getContext('2d');
    const W = canvas.width, H = canvas.height, L = 72, R = 12, T = 12, B = 42;
    const [x0, x1, y0, y1] = view;
    const X = (x) => L + ((x - x0) / (x1 - x0)) * (W - L - R);
    const Y = (y) => H - B - ((y - y0) / (y1 - y0)) * (H - T - B);
    g.clearRect(0, 0, W, H);
    g.font = '12px sans-serif';
    g.lineWidth = 1;
    g.strokeStyle = '#e3e3e3';
    g.fillStyle = '#333';
    g.textAlign = 'center';
    for (const t of ticks(x0, x1, 6)) {
      const px = X(t);
      g.beginPath(); g.moveTo(px, T); g.lineTo(px, H - B); g.stroke();
      g.fillText(label(t), px, H - B + 15);
    }
    g.textAlign = 'right';
    for (const t of ticks(y0, y1, 5)) {
      const py = Y(t);
      g.beginPath(); g.moveTo(L, py); g.lineTo(W - R, py); g.stroke();
      g.fillText(f.log_y ? '1e' + label(t) : label(t), L - 5, py + 4);
    }
    g.textAlign = 'center';
    g.fillText(f.x_label, L + (W - L - R) / 2, H - 8);
    g.save();
    g.translate(14, T + (H - T - B) / 2);
    g.rotate(-Math.PI / 2);
    g.fillText(f.y_label, 0, 0);
    g.restore();
    g.save();
    g.beginPath(); g.rect(L, T, W - L - R, H - T - B); g.clip();
    f.series.forEach((s, k) => {
      g.strokeStyle = g.fillStyle = COLORS[k % COLORS.length];
      g.beginPath();
      let pen = false;
      const dot = s.x.length < 100 ? 5 : 2;
      for (let i = 0; i < s.x.length; i++) {
        const y = yOf(f, s.y[i]);
        if (!isFinite(y) || !isFinite(s.x[i])) { pen = false; continue; }
        const px = X(s.x[i]), py = Y(y);
        if (f.scatter) g.fillRect(px - dot / 2, py - dot / 2, dot, dot);
        else if (pen) g.lineTo(px, py);
        else { g.moveTo(px, py); pen = true; }
      }
      if (!f.scatter) g.stroke();
    });
    g.restore();
    g.strokeStyle = '#999';
    g.strokeRect(L, T, W - L - R, H - T - B);
    g.textAlign = 'left';
    f.series.forEach((s, k) => {
      g.fillStyle = COLORS[k % COLORS.length];
      g.fillRect(L + 8, T + 7 + k * 15, 12, 3);
      g.fillStyle = '#333';
      g.fillText(s.label, L + 24, T + 12 + k * 15);
    });
    return { L, R, T, B, W, H };
  }

  function csv(f) {
    const rows = ['series,' + f.x_label + ',' + f.y_label];
    for (const s of f.series) {
      for (let i = 0; i < s.x.length; i++) rows.push('"' + s.label + '",' + s.x[i] + ',' + s.y[i]);
    }
    return rows.join('\n') + '\n';
  }

  function wire(fig, f) {
    const canvas = fig.querySelector('canvas');
    const full = extent(f);
    let view = full.slice();
    let box = draw(canvas, f, view);
    const at = (e) => {
      const r = canvas.getBoundingClientRect();
      const px = ((e.clientX - r.left) * canvas.width) / r.width;
      const py = ((e.clientY - r.top) * canvas.height) / r.height;
      return [
        view[0] + ((px - box.L) / (box.W - box.L - box.R)) * (view[1] - view[0]),
        view[2] + ((box.H - box.B - py) / (box.H - box.T - box.B)) * (view[3] - view[2]),
      ];
    };
    let drag = null;
    canvas.addEventListener('mousedown', (e) => { drag = { from: at(e), view: view.slice(), pan: e.shiftKey }; });
    canvas.addEventListener('mousemove', (e) => {
      if (!drag || !drag.pan) return;
      const [x, y] = at(e);
      const dx = x - drag.from[0], dy = y - drag.from[1];
      view = [view[0] - dx, view[1] - dx, view[2] - dy, view[3] - dy];
      box = draw(canvas, f, view);
    });
    window.addEventListener('mouseup', (e) => {
      if (!drag) return;
      if (!drag.pan) {
        const [x, y] = at(e);
        const [a, b] = drag.from;
        if (Math.abs(x - a) > (view[1] - view[0]) * 0.01 && Math.abs(y - b) > (view[3] - view[2]) * 0.01) {
          view = [Math.min(a, x), Math.max(a, x), Math.min(b, y), Math.max(b, y)];
          box = draw(canvas, f, view);
        }
      }
      drag = null;
    });
    canvas.addEventListener('wheel', (e) => {
      e.preventDefault();
      const [x] = at(e);
      const k = e.deltaY > 0 ? 1.25 : 0.8;
      view = [x - (x - view[0]) * k, x + (view[1] - x) * k, view[2], view[3]];
      box = draw(canvas, f, view);
    }, { passive: false });
    canvas.addEventListener('dblclick', () => { view = full.slice(); box = draw(canvas, f, view); });
    fig.querySelector('button.csv').addEventListener('click', () => {
      const a = document.createElement('a');
      a.href = URL.createObjectURL(new Blob([csv(f)], { type: 'text/csv' }));
      a.download = f.id + '.csv';
      a.click();
    });
    fig.dataset.drawn = '1';
  }

  let drawn = 0;
  for (const f of figures) {
    const fig = document.getElementById(f.id);
    if (fig) { wire(fig, f); drawn++; }
  }
  const ms = performance.now() - started;
  document.getElementById('status').textContent =
    'plots drawn: ' + drawn + ' of ' + figures.length + ' in ' + ms.toFixed(0) + ' ms';
})();
