"""Report figures drawn with Pillow alone (no plotting stack to install on a bare GPU machine): a grouped bar
chart with interval whiskers (success per policy and camera protocol), a line chart (training loss) and a sweep
chart (success against an ordered setting, e.g. the camera shift, one line per policy with its intervals)."""

import itertools
import math
import pathlib
from collections.abc import Mapping, Sequence

from PIL import Image, ImageDraw, ImageFont

# Tableau-10 colours: distinguishable, and the usual look of such figures.
PALETTE = ("#4e79a7", "#f28e2b", "#59a14f", "#e15759", "#76b7b2", "#edc948", "#b07aa1", "#ff9da7", "#9c755f")
_MARGIN = {"left": 70, "right": 20, "top": 58, "bottom": 60}


def _font(size: int) -> ImageFont.ImageFont:
    return ImageFont.load_default(size=size)


def _axes(draw, box, y_range, y_label, title, fonts, y_ticks, tick_label=lambda v: f"{v:g}"):
    """Frame, horizontal grid and y tick labels of the plot area `box` (x0, y0, x1, y1) in pixels."""
    x0, y0, x1, y1 = box
    lo, hi = y_range
    for tick in y_ticks:
        y = y1 - (tick - lo) / (hi - lo) * (y1 - y0)
        draw.line([(x0, y), (x1, y)], fill="#dddddd")
        label = tick_label(tick)
        w = draw.textlength(label, font=fonts["small"])
        draw.text((x0 - 6 - w, y - 7), label, fill="black", font=fonts["small"])
    draw.rectangle(box, outline="black")
    draw.text((x0, 8), title, fill="black", font=fonts["title"])
    draw.text((6, y0 - 20), y_label, fill="black", font=fonts["small"])


def _nice_ticks(lo: float, hi: float, count: int = 5) -> list[float]:
    """About `count` round tick values covering [lo, hi]."""
    span = max(hi - lo, 1e-12)
    raw = span / count
    step = 10 ** math.floor(math.log10(raw))
    step *= next(m for m in (1, 2, 2.5, 5, 10) if m * step >= raw)
    first = math.ceil(lo / step) * step
    return [first + i * step for i in range(int((hi - first) / step + 1e-9) + 1)]


def _legend(draw, names, x, y, fonts):
    for i, name in enumerate(names):
        draw.rectangle([x, y + 18 * i + 3, x + 12, y + 18 * i + 15], fill=PALETTE[i % len(PALETTE)])
        draw.text((x + 18, y + 18 * i), name, fill="black", font=fonts["small"])


def grouped_bars(
    path: str | pathlib.Path, groups: Sequence[str], series: Sequence[str], values: Mapping[tuple[str, str], tuple],
    *, title: str, y_label: str = "success (%)", y_max: float = 100.0, size: tuple[int, int] = (900, 480),
) -> None:  # fmt: skip
    """values[(series, group)] = (value, low, high) in y units (missing pairs are left out); one cluster of bars
    per group, one colour per series, whiskers from low to high."""
    fonts = {"small": _font(13), "title": _font(16)}
    legend_w = 20 + max(ImageDraw.Draw(Image.new("RGB", (1, 1))).textlength(s, font=fonts["small"]) for s in series)
    image = Image.new("RGB", size, "white")
    draw = ImageDraw.Draw(image)
    box = (_MARGIN["left"], _MARGIN["top"], size[0] - _MARGIN["right"] - legend_w - 10, size[1] - _MARGIN["bottom"])
    x0, y0, x1, y1 = box
    _axes(draw, box, (0, y_max), y_label, title, fonts, _nice_ticks(0, y_max))

    def y_of(v: float) -> float:
        return y1 - min(max(v, 0.0), y_max) / y_max * (y1 - y0)

    cluster = (x1 - x0) / len(groups)
    bar_w = 0.8 * cluster / len(series)
    for g, group in enumerate(groups):
        left = x0 + g * cluster + 0.1 * cluster
        label_w = draw.textlength(group, font=fonts["small"])
        draw.text((x0 + (g + 0.5) * cluster - label_w / 2, y1 + 8), group, fill="black", font=fonts["small"])
        for s, name in enumerate(series):
            if (name, group) not in values:
                continue
            value, low, high = values[(name, group)]
            bx = left + s * bar_w
            draw.rectangle([bx + 1, y_of(value), bx + bar_w - 1, y1], fill=PALETTE[s % len(PALETTE)])
            mid = bx + bar_w / 2
            draw.line([(mid, y_of(low)), (mid, y_of(high))], fill="black", width=2)
            for y in (y_of(low), y_of(high)):
                draw.line([(mid - bar_w / 5, y), (mid + bar_w / 5, y)], fill="black", width=2)
    _legend(draw, series, x1 + 12, y0, fonts)
    image.save(path)


def line_chart(
    path: str | pathlib.Path, curves: Mapping[str, tuple[Sequence[float], Sequence[float]]], *, title: str,
    x_label: str, y_label: str, log_y: bool = False, size: tuple[int, int] = (900, 420),
) -> None:  # fmt: skip
    """curves[name] = (x values, y values); one colour per curve. log_y plots log10(y) (y > 0)."""
    fonts = {"small": _font(13), "title": _font(16)}
    curves = {k: v for k, v in curves.items() if len(v[0])}
    names = list(curves)
    legend_w = 20 + max((ImageDraw.Draw(Image.new("RGB", (1, 1))).textlength(s, font=fonts["small"]) for s in names),
                        default=0)  # fmt: skip
    image = Image.new("RGB", size, "white")
    draw = ImageDraw.Draw(image)
    box = (_MARGIN["left"], _MARGIN["top"], size[0] - _MARGIN["right"] - legend_w - 10, size[1] - _MARGIN["bottom"])
    x0, y0, x1, y1 = box

    def tf(y: float) -> float:
        return math.log10(max(y, 1e-12)) if log_y else y

    xs = [x for x_values, _ in curves.values() for x in x_values] or [0, 1]
    ys = [tf(y) for _, y_values in curves.values() for y in y_values] or [0, 1]
    x_lo, x_hi = min(xs), max(max(xs), min(xs) + 1)
    y_lo, y_hi = min(ys), max(ys)
    pad = 0.05 * max(y_hi - y_lo, 1e-6)
    y_lo, y_hi = y_lo - pad, y_hi + pad
    ticks = _nice_ticks(y_lo, y_hi)
    tick_label = (lambda v: f"{10**v:.3g}") if log_y else (lambda v: f"{v:g}")
    _axes(draw, box, (y_lo, y_hi), y_label + (" (log scale)" if log_y else ""), title, fonts, ticks, tick_label)
    for tick in _nice_ticks(x_lo, x_hi):
        x = x0 + (tick - x_lo) / (x_hi - x_lo) * (x1 - x0)
        label = f"{tick:g}"
        draw.text(
            (x - draw.textlength(label, font=fonts["small"]) / 2, y1 + 6), label, fill="black", font=fonts["small"]
        )
    draw.text(((x0 + x1) / 2 - draw.textlength(x_label, font=fonts["small"]) / 2, y1 + 26), x_label, fill="black",
              font=fonts["small"])  # fmt: skip
    for i, (x_values, y_values) in enumerate(curves.values()):
        points = [
            (x0 + (x - x_lo) / (x_hi - x_lo) * (x1 - x0), y1 - (tf(y) - y_lo) / (y_hi - y_lo) * (y1 - y0))
            for x, y in zip(x_values, y_values, strict=True)
        ]
        if len(points) == 1:
            px, py = points[0]
            draw.ellipse([px - 3, py - 3, px + 3, py + 3], fill=PALETTE[i % len(PALETTE)])
        else:
            draw.line(points, fill=PALETTE[i % len(PALETTE)], width=2)
    _legend(draw, names, x1 + 12, y0, fonts)
    image.save(path)


def sweep_chart(
    path: str | pathlib.Path, steps: Sequence[str], series: Mapping[str, Sequence[tuple | None]], *, title: str,
    x_label: str, y_label: str = "success (%)", y_max: float = 100.0, dashed: Sequence[str] = (),
    size: tuple[int, int] = (900, 460),
) -> None:  # fmt: skip
    """series[name][k] = (value, low, high) at the k-th of the ordered `steps` (x labels), or None where not
    measured; one line per series through its measured steps, whiskers from low to high. Series named in
    `dashed` are drawn as dashed lines (controls, e.g. a blind policy)."""
    fonts = {"small": _font(13), "title": _font(16)}
    names = list(series)
    legend_w = 20 + max((ImageDraw.Draw(Image.new("RGB", (1, 1))).textlength(s, font=fonts["small"]) for s in names),
                        default=0)  # fmt: skip
    image = Image.new("RGB", size, "white")
    draw = ImageDraw.Draw(image)
    box = (_MARGIN["left"], _MARGIN["top"], size[0] - _MARGIN["right"] - legend_w - 10, size[1] - _MARGIN["bottom"])
    x0, y0, x1, y1 = box
    _axes(draw, box, (0, y_max), y_label, title, fonts, _nice_ticks(0, y_max))
    slot = (x1 - x0) / max(len(steps), 1)
    xs = [x0 + slot * (k + 0.5) for k in range(len(steps))]
    for x, label in zip(xs, steps, strict=True):
        for j, line in enumerate(label.split("\n")):
            w = draw.textlength(line, font=fonts["small"])
            draw.text((x - w / 2, y1 + 6 + 15 * j), line, fill="black", font=fonts["small"])
    draw.text(((x0 + x1) / 2 - draw.textlength(x_label, font=fonts["small"]) / 2, y1 + 38), x_label, fill="black",
              font=fonts["small"])  # fmt: skip
    to_y = lambda v: y1 - v / y_max * (y1 - y0)
    for i, name in enumerate(names):
        colour = PALETTE[i % len(PALETTE)]
        offset = (i - (len(names) - 1) / 2) * min(6.0, slot / (2 * max(len(names), 1)))  # whiskers side by side
        points = [(xs[k] + offset, cell) for k, cell in enumerate(series[name]) if cell is not None]
        line = [(x, to_y(cell[0])) for x, cell in points]
        for a, b in itertools.pairwise(line):
            if name in dashed:
                for t in range(0, 10, 2):
                    draw.line([(a[0] + (b[0] - a[0]) * t / 10, a[1] + (b[1] - a[1]) * t / 10),
                               (a[0] + (b[0] - a[0]) * (t + 1) / 10, a[1] + (b[1] - a[1]) * (t + 1) / 10)],
                              fill=colour, width=2)  # fmt: skip
            else:
                draw.line([a, b], fill=colour, width=2)
        for x, (value, low, high) in points:
            draw.line([(x, to_y(low)), (x, to_y(high))], fill=colour, width=1)
            for y in (to_y(low), to_y(high)):
                draw.line([(x - 3, y), (x + 3, y)], fill=colour, width=1)
            draw.ellipse([x - 3, to_y(value) - 3, x + 3, to_y(value) + 3], fill=colour)
    _legend(draw, names, x1 + 12, y0, fonts)
    image.save(path)
