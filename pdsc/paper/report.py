"""The reproduction report: ``report.md`` and a standalone ``report.html``, from the files alone.

:func:`write_report` reads what :func:`pdsc.paper.reproduce.reproduce` wrote to a folder
(``comparison.csv``, ``sensitivity.csv``, ``claims.csv``, ``metadata.json``), so
that every number of the report comes from a file of the same run. It draws
``figures/contour_error.png`` (the paper's and our means per contour, log scale)
and ``figures/sensitivity.png`` (each reading's ratio to the defaults), and
writes the report as Markdown (figures linked) and as one HTML page (figures
embedded as base64 PNG). The document is a list of blocks rendered twice, so
the two cannot differ.
"""

from __future__ import annotations

import base64
import csv
import html
import json
from pathlib import Path

import numpy as np

from pdsc.paper.claims import CLAIMS, CONTROLLERS, check_claims
from pdsc.plotting import COLORS, _figure
from pdsc.util.files import atomic_write, write_text
from pdsc.util.folder import OutputFolder

__all__ = [
    "CONTOURS",
    "bar_figure",
    "sensitivity_figure",
    "report_blocks",
    "to_markdown",
    "to_html",
    "write_report",
]

CONTOURS = ("zigzag", "diamond", "circle", "epitrochoid")


def _read_csv(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _num(text):
    return float(text) if text not in ("", None) else np.nan


def _mm(v, digits=4):
    return "—" if not np.isfinite(v) else f"{v * 1e3:.{digits}g}"


def _ranking(values: dict) -> str:
    ok = {k: v for k, v in values.items() if np.isfinite(v)}
    return " < ".join(sorted(ok, key=ok.get)) if ok else "—"


# ------------------------------------------------------------------ figures
def bar_figure(comparison):
    """Per contour: the paper's and our mean contour error per controller, log scale."""
    fig = _figure(figsize=(10, 6.5))
    axes = fig.subplots(2, 2).ravel()
    x = np.arange(len(CONTROLLERS))
    for ax, contour in zip(axes, CONTOURS):
        rows = {r["controller"]: r for r in comparison if r["contour"] == contour}
        paper = [_num(rows[k]["paper_mean"]) * 1e3 for k in CONTROLLERS]
        ours = [_num(rows[k]["ours_mean"]) * 1e3 for k in CONTROLLERS]
        ax.bar(x - 0.2, paper, 0.4, color="0.65", label="paper")
        ax.bar(x + 0.2, ours, 0.4, color=[COLORS[k] for k in CONTROLLERS], label="pdsc")
        ax.set_yscale("log")
        ax.set_xticks(x, CONTROLLERS)
        ax.set_title(f"{contour}: mean contour error")
        ax.set_ylabel("mm (log scale)")
        ax.grid(axis="y", alpha=0.3, which="both")
        ax.legend(fontsize=8, labels=["paper (grey)", "pdsc (colour)"])
    fig.tight_layout()
    return fig


def sensitivity_figure(sensitivity):
    """Heat map of log2(mean / default mean): one row per reading, one column per case."""
    keys = list(dict.fromkeys(r["reading"] for r in sensitivity))
    cases = [(c, k) for c in CONTOURS for k in CONTROLLERS]
    grid = np.full((len(keys), len(cases)), np.nan)
    for r in sensitivity:
        grid[keys.index(r["reading"]), cases.index((r["contour"], r["controller"]))] = np.log2(_num(r["ratio"]))
    fig = _figure(figsize=(11, 0.38 * len(keys) + 2.2))
    ax = fig.subplots()
    lim = max(1.0, float(np.nanmax(np.abs(grid))) if np.isfinite(grid).any() else 1.0)
    im = ax.imshow(np.ma.masked_invalid(grid), cmap="RdBu_r", vmin=-lim, vmax=lim, aspect="auto")
    ax.set_yticks(range(len(keys)), keys)
    ax.set_xticks(range(len(cases)), [f"{c[:4]} {k}" for c, k in cases], rotation=60, ha="right", fontsize=8)
    for i in range(len(keys)):
        for j in range(len(cases)):
            v = grid[i, j]
            ax.text(j, i, "n/a" if not np.isfinite(v) else f"{2 ** v:.2g}", ha="center", va="center", fontsize=6)
    fig.colorbar(im, ax=ax, label="log2(mean / default mean)")
    ax.set_title("mean contour error under each reading, relative to the defaults (cell: ratio)")
    fig.tight_layout()
    return fig


# ------------------------------------------------------------------ content
def _comparison_blocks(comparison):
    blocks = [("h", 2, "The paper's tables and ours"),
              ("p", "Contour error in mm, mean and SD over the run, defaults of pdsc (docs/readings.md); "
                    "ratio = our mean / the paper's. The paper's values are Tables 4, 5, 7 and 8 as shipped in "
                    "pdsc/paper/data/paper_contour_error.csv.")]
    for contour in CONTOURS:
        rows = [r for r in comparison if r["contour"] == contour]
        body = [[r["controller"], _mm(_num(r["paper_mean"])), _mm(_num(r["paper_sd"])), _mm(_num(r["ours_mean"])),
                 _mm(_num(r["ours_sd"])), f"{_num(r['ratio']):.3g}"] for r in rows]
        paper = _ranking({r["controller"]: _num(r["paper_mean"]) for r in rows})
        ours = _ranking({r["controller"]: _num(r["ours_mean"]) for r in rows})
        blocks += [("h", 3, contour),
                   ("table", ["controller", "paper mean", "paper SD", "ours mean", "ours SD", "ratio"], body),
                   ("p", f"Ranking, lowest mean first: paper {paper}; ours {ours}"
                         f"{' (the same)' if paper == ours else ''}.")]
    blocks.append(("img", "figures/contour_error.png", "mean contour error, paper and pdsc, log scale"))
    return blocks


def _claim_blocks(claims):
    held = sum(r["holds"] == "holds" for r in claims)
    measured = sum(r["holds"] != "not measured" for r in claims)
    body = [[r["contour"], r["topic"], r["claim"], f"{r['paper_pct']} %" if r["paper_pct"] else "", r["ours"],
             r["holds"]] for r in claims]
    return [("h", 2, "The paper's claims, checked"),
            ("p", f"{held} of {measured} claims hold under the defaults (claims.csv). A claim \"A is p % lower "
                  "than B\" holds when A < B, and our percentage stands beside the paper's. Tracking error without "
                  "a joint is the mean over the joints of mean |e_i(t)|, e = q_d(t) - q(t), for all four "
                  "controllers; synchronization error of joint j is mean |eps_j| (PSC: eps = T e over all joints; "
                  "PDSC: over the slaves on e_s(q_m)). \"An order of magnitude\" holds at a ratio of at most "
                  "10^-0.5. See pdsc.paper.claims."),
            ("table", ["contour", "topic", "claim (paper)", "paper", "ours", "verdict"], body)]


def _reading_summary(sensitivity, default):
    """Per reading: its rows, the ratio range, the case moved most, rankings changed, contour claims holding."""
    out = []
    contour_claims = [c for c in CLAIMS if c.topic == "contour"]
    base = sum(c.holds is True for c in check_claims(default, contour_claims))
    for key in dict.fromkeys(r["reading"] for r in sensitivity):
        rows = [r for r in sensitivity if r["reading"] == key]
        ratios = {(r["contour"], r["controller"]): _num(r["ratio"]) for r in rows}
        finite = {k: v for k, v in ratios.items() if np.isfinite(v)}
        summary = {(r["contour"], r["controller"], "contour_error", ""): (_num(r["mean_m"]), _num(r["sd_m"]))
                   for r in rows}
        # Contours with a run missing are left out of the rankings (their status says why).
        complete = [c for c in CONTOURS if all(np.isfinite(ratios.get((c, k), np.nan)) for k in CONTROLLERS)]
        order = {c: _ranking({k: summary[(c, k, "contour_error", "")][0] for k in CONTROLLERS}) for c in complete}
        changed = [c for c in complete
                   if order[c] != _ranking({k: default[(c, k, "contour_error", "")][0] for k in CONTROLLERS})]
        held = sum(c.holds is True for c in check_claims(summary, contour_claims))
        most = max(finite, key=lambda k: abs(np.log(finite[k]))) if finite else None
        pdsc_best = [c for c in complete if order[c].startswith("PDSC")]
        out.append({"key": key, "kind": rows[0]["kind"], "point": rows[0]["point"], "setting": rows[0]["setting"],
                    "lo": min(finite.values()) if finite else np.nan, "hi": max(finite.values()) if finite else np.nan,
                    "most": most, "most_ratio": finite.get(most, np.nan), "changed": changed, "held": held,
                    "pdsc_best": pdsc_best, "failed": sorted({r["status"] for r in rows if r["status"] != "ok"}),
                    "n": len(contour_claims), "base": base, "n_lower": sum(v < 1 for v in finite.values()),
                    "n_cases": len(finite)})
    return out


def _sensitivity_blocks(summaries):
    body = []
    for s in summaries:
        most = "—" if s["most"] is None else f"{s['most'][0]} {s['most'][1]} ×{s['most_ratio']:.3g}"
        note = "; ".join(s["failed"])
        body.append([s["key"], s["kind"], s["setting"], f"{s['lo']:.3g} – {s['hi']:.3g}", most,
                     ", ".join(s["changed"]) or "none", f"{s['held']} / {s['n']}",
                     ", ".join(s["pdsc_best"]) or "none", note[:160]])
    n, base = (summaries[0]["n"], summaries[0]["base"]) if summaries else (0, 0)
    return [("h", 2, "Which readings move which numbers"),
            ("p", "Each row is the study with one reading changed (sensitivity.csv). Ratios are that study's mean "
                  "contour error over the default's, over the 16 cases; \"rankings changed\" lists the contours "
                  f"whose order of the four controllers differs from the defaults'; contour claims holding counts "
                  f"the contour-error claims of the table above that hold under the reading (defaults: {base} / "
                  f"{n}). Diagnostics are no reading of the paper."),
            ("table", ["reading", "kind", "setting", "ratio range", "moved most", "rankings changed",
                       "contour claims holding", "PDSC lowest on", "runs not finished"], body),
            ("p", "Contours with a run that did not finish are left out of that reading's rankings; its "
                  "contour claims on them count as not holding."),
            ("img", "figures/sensitivity.png", "ratio of each reading's mean contour error to the default's")]


def _conclusion_blocks(comparison, claims, summaries):
    ratio = {(r["contour"], r["controller"]): _num(r["ratio"]) for r in comparison}
    same_rank = [c for c in CONTOURS
                 if _ranking({r["controller"]: _num(r["paper_mean"]) for r in comparison if r["contour"] == c})
                 == _ranking({r["controller"]: _num(r["ours_mean"]) for r in comparison if r["contour"] == c})]
    ours_best = [c for c in CONTOURS
                 if _ranking({r["controller"]: _num(r["ours_mean"]) for r in comparison
                              if r["contour"] == c}).startswith("PDSC")]
    held = sum(r["holds"] == "holds" for r in claims)
    measured = sum(r["holds"] != "not measured" for r in claims)
    by_topic = {t: (sum(r["holds"] == "holds" for r in claims if r["topic"] == t),
                    sum(r["holds"] != "not measured" for r in claims if r["topic"] == t))
                for t in ("contour", "tracking", "synchronization")}
    td = [ratio[(c, k)] for c in CONTOURS for k in ("TDC-PD", "PSC")]
    pdsc = [ratio[(c, "PDSC")] for c in CONTOURS]
    readings = [s for s in summaries if s["kind"] == "reading"]
    strongest = sorted(readings, key=lambda s: -max(abs(np.log(s["lo"])), abs(np.log(s["hi"])))
                       if np.isfinite(s["lo"]) else 0)[:3]
    all_four = [s["key"] for s in summaries if len(s["pdsc_best"]) == 4]
    diag = {s["key"]: s for s in summaries if s["kind"] == "diagnostic"}
    items = [
        f"Size: our time-domain contour errors are {min(td):.2g}–{max(td):.2g} times the paper's; "
        f"PDSC's are {min(pdsc):.2g}–{max(pdsc):.2g} times.",
        f"The ranking of the four controllers is the paper's on {', '.join(same_rank) or 'no contour'}; PDSC has the "
        f"lowest mean contour error on {', '.join(ours_best) or 'no contour'} (the paper: on all four).",
        f"{held} of {measured} relative claims hold: contour {by_topic['contour'][0]}/{by_topic['contour'][1]}, "
        f"tracking {by_topic['tracking'][0]}/{by_topic['tracking'][1]}, synchronization "
        f"{by_topic['synchronization'][0]}/{by_topic['synchronization'][1]}.",
    ]
    if strongest:
        items.append("The readings that move the numbers most: " + "; ".join(
            f"{s['key']} ({s['setting']}: ×{s['lo']:.2g}–{s['hi']:.2g})" for s in strongest) + ".")
    items.append(("Under " + ", ".join(all_four) + " PDSC is lowest on all four contours." if all_four else
                  "No single reading makes PDSC the lowest on all four contours."))
    for key, what in (("gravity=off", "gravity"), ("friction=off", "friction")):
        if key in diag and np.isfinite(diag[key]["lo"]):
            items.append(f"Without {what} (a diagnostic) the contour errors are ×{diag[key]['lo']:.2g}–"
                         f"{diag[key]['hi']:.2g} of the defaults' ({diag[key]['n_lower']} of {diag[key]['n_cases']} "
                         f"cases lower).")
    for s in summaries:
        if s["failed"]:
            items.append(f"Under {s['key']} ({s['setting']}) some runs could not be made: {s['failed'][0]}"
                         + (f" (and {len(s['failed']) - 1} more)" if len(s["failed"]) > 1 else "") + ".")
    return [("h", 2, "Conclusion"), ("ul", items),
            ("p", "The paper does not state these readings (the floor on the master's rate, "
                  "the friction's smoothing, the PSC law, the sampling of the statistics, the lookup outside a "
                  "segment), and its numbers depend on them by the factors shown; where a claim does not hold, the "
                  "measurements point to those choices and do not settle which the authors made.")]


def report_blocks(out_dir) -> list:
    """The report as blocks, from the files in ``out_dir`` (see the module docstring)."""
    out = Path(out_dir)
    comparison = _read_csv(out / "comparison.csv")
    sensitivity = _read_csv(out / "sensitivity.csv")
    claims = _read_csv(out / "claims.csv")
    meta = json.loads((out / "metadata.json").read_text())
    default = {(r["contour"], r["controller"], "contour_error", ""): (_num(r["ours_mean"]), _num(r["ours_sd"]))
               for r in comparison}
    summaries = _reading_summary(sensitivity, default)
    d = meta["default"]["readings"]
    head = [("h", 1, "Reproduction of Ouyang & Pano (2014), Sec. 5"),
            ("p", f"Made by `{meta.get('command') or 'pdsc reproduce'}` in {meta['wall_time_s']:.0f} s wall "
                  f"(pdsc {meta['versions'].get('pdsc')}, pin {meta['versions'].get('pin')}); every number below "
                  "comes from comparison.csv, sensitivity.csv, claims.csv and metadata.json of the same run. "
                  f"Defaults: PSC coupling {d['psc_coupling']}, position-domain statistics sampled "
                  f"{'equidistantly in the master' if d['pd_sampling'] == 'master' else 'in time'}, v_min "
                  f"{d['master_rate_floor']['v_min_rad_s']:g} rad/s, lookup band {d['lookup_margin_rad']:g} rad, "
                  f"friction {d['friction'].get('sign_smoothing', 'none')}"
                  + (f", runs cut at t = {d['t_end']:g} s (a shortened reproduction)" if d.get("t_end") else "")
                  + ".")]
    return (head + _comparison_blocks(comparison) + _claim_blocks(claims) + _sensitivity_blocks(summaries)
            + _conclusion_blocks(comparison, claims, summaries))


# ------------------------------------------------------------------ rendering
def to_markdown(blocks) -> str:
    lines = []
    for b in blocks:
        if b[0] == "h":
            lines += ["#" * b[1] + " " + b[2], ""]
        elif b[0] == "p":
            lines += [b[1], ""]
        elif b[0] == "ul":
            lines += [f"- {item}" for item in b[1]] + [""]
        elif b[0] == "table":
            lines += ["| " + " | ".join(b[1]) + " |", "|" + "---|" * len(b[1])]
            lines += ["| " + " | ".join(str(c).replace("|", "\\|") for c in row) + " |" for row in b[2]] + [""]
        elif b[0] == "img":
            lines += [f"![{b[2]}]({b[1]})", ""]
    return "\n".join(lines)


def _inline(text):
    """Escaped text with `code` spans."""
    parts = html.escape(text).split("`")
    return "".join(f"<code>{p}</code>" if i % 2 else p for i, p in enumerate(parts))


def to_html(blocks, base_dir) -> str:
    body = []
    for b in blocks:
        if b[0] == "h":
            body.append(f"<h{b[1]}>{_inline(b[2])}</h{b[1]}>")
        elif b[0] == "p":
            body.append(f"<p>{_inline(b[1])}</p>")
        elif b[0] == "ul":
            body.append("<ul>" + "".join(f"<li>{_inline(i)}</li>" for i in b[1]) + "</ul>")
        elif b[0] == "table":
            head = "".join(f"<th>{_inline(h)}</th>" for h in b[1])
            rows = "".join("<tr>" + "".join(f"<td>{_inline(str(c))}</td>" for c in row) + "</tr>" for row in b[2])
            body.append(f"<table><thead><tr>{head}</tr></thead><tbody>{rows}</tbody></table>")
        elif b[0] == "img":
            data = base64.b64encode((Path(base_dir) / b[1]).read_bytes()).decode()
            body.append(f'<figure><img alt="{html.escape(b[2])}" src="data:image/png;base64,{data}">'
                        f"<figcaption>{_inline(b[2])}</figcaption></figure>")
    style = ("body{font-family:system-ui,sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;line-height:1.45}"
             "table{border-collapse:collapse;margin:0.5em 0 1em}td,th{border:1px solid #ccc;padding:3px 7px;"
             "font-size:0.9em;text-align:left}th{background:#f3f3f3}img{max-width:100%}"
             "code{background:#f3f3f3;padding:0 3px}")
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            "<title>pdsc: reproduction of Ouyang &amp; Pano (2014)</title>"
            f"<style>{style}</style></head><body>\n" + "\n".join(body) + "\n</body></html>\n")


def write_report(out_dir, folder=None) -> tuple:
    """Figures, ``report.md`` and ``report.html`` in ``out_dir``, from its files, each written
    whole or not at all; returns the two paths.

    ``folder``: the :class:`~pdsc.util.folder.OutputFolder` of ``out_dir`` the caller holds
    (the files are recorded in it); default: one entered here, on the files of this report.
    """
    if folder is None:
        with OutputFolder(out_dir, "pdsc report", lock=True) as own:
            own.record(*(f for f in own.previous if f not in _REPORT_FILES))
            return write_report(out_dir, own)
    out = Path(out_dir)
    for name, figure in (("contour_error", bar_figure(_read_csv(out / "comparison.csv"))),
                         ("sensitivity", sensitivity_figure(_read_csv(out / "sensitivity.csv")))):
        with atomic_write(folder.path(f"figures/{name}.png"), "wb") as fh:
            figure.savefig(fh, format="png", dpi=100)
    blocks = report_blocks(out)
    write_text(folder.path("report.md"), to_markdown(blocks))
    write_text(folder.path("report.html"), to_html(blocks, out))
    return out / "report.md", out / "report.html"


#: The files :func:`write_report` writes.
_REPORT_FILES = ("figures/contour_error.png", "figures/sensitivity.png", "report.md", "report.html")
