//! Self-contained HTML: `report.html` beside `report.md`, `compare.html` beside `compare.md`.
//!
//! The tables are the Markdown report's own tables, converted by a small converter that knows
//! exactly what [`crate::render_markdown`] and [`crate::render_compare_markdown`] write
//! (headings, paragraphs, lists, pipe tables, `code`); the pictures are inlined SVG. No script,
//! no external style sheet, font or image: the file opens offline in any browser.

use crate::compare::{render_compare_markdown, CompareReport};
use crate::run_report::{render_markdown, RunReport};

/// A picture: caption and SVG text.
#[derive(Debug, Clone)]
pub struct Figure {
    /// Caption (what the picture shows).
    pub caption: String,
    /// The SVG document.
    pub svg: String,
}

const STYLE: &str =
    "body{font-family:sans-serif;margin:2em auto;max-width:1200px;padding:0 1em;color:#111}\
table{border-collapse:collapse;margin:0.5em 0 1.2em;font-size:13px}\
th,td{border:1px solid #bbb;padding:2px 6px}th{background:#eee}td.n{text-align:right}\
code{background:#f3f3f3;padding:0 2px}\
figure{margin:1em 0 2em;border:1px solid #ddd;padding:6px}\
figure svg{max-width:100%;height:auto;display:block}\
figcaption{font-size:14px;margin-bottom:4px;color:#333}";

/// Escapes text for HTML.
pub fn escape(s: &str) -> String {
    let mut o = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => o.push_str("&amp;"),
            '<' => o.push_str("&lt;"),
            '>' => o.push_str("&gt;"),
            '"' => o.push_str("&quot;"),
            _ => o.push(c),
        }
    }
    o
}

/// Inline Markdown: `code` spans, everything else escaped.
fn inline(s: &str) -> String {
    let mut out = String::new();
    for (i, part) in s.split('`').enumerate() {
        if i % 2 == 1 {
            out.push_str("<code>");
            out.push_str(&escape(part));
            out.push_str("</code>");
        } else {
            out.push_str(&escape(part));
        }
    }
    out
}

fn cells(line: &str) -> Vec<&str> {
    let t = line.trim();
    let t = t.strip_prefix('|').unwrap_or(t);
    let t = t.strip_suffix('|').unwrap_or(t);
    t.split('|').map(str::trim).collect()
}

/// Converts the Markdown driftfuse writes to HTML; `after_section(k)` is called at the end of
/// the k-th `## ` section (0-based) and its HTML is appended there.
fn markdown_to_html(md: &str, after_section: &mut dyn FnMut(usize) -> String) -> String {
    let lines: Vec<&str> = md.lines().collect();
    let mut out = String::new();
    let mut section: Option<usize> = None;
    let mut next_section = 0usize;
    let mut i = 0;
    let mut in_list = false;
    let close_list = |out: &mut String, in_list: &mut bool| {
        if *in_list {
            out.push_str("</ul>\n");
            *in_list = false;
        }
    };
    while i < lines.len() {
        let l = lines[i];
        if let Some(h) = l.strip_prefix("## ") {
            close_list(&mut out, &mut in_list);
            if let Some(k) = section {
                out.push_str(&after_section(k));
            }
            section = Some(next_section);
            next_section += 1;
            out.push_str(&format!("<h2>{}</h2>\n", inline(h)));
        } else if let Some(h) = l.strip_prefix("# ") {
            close_list(&mut out, &mut in_list);
            out.push_str(&format!("<h1>{}</h1>\n", inline(h)));
        } else if let Some(item) = l.strip_prefix("- ") {
            if !in_list {
                out.push_str("<ul>\n");
                in_list = true;
            }
            out.push_str(&format!("<li>{}</li>\n", inline(item)));
        } else if l.trim_start().starts_with('|') {
            close_list(&mut out, &mut in_list);
            let head = cells(l);
            let aligns: Vec<bool> = lines
                .get(i + 1)
                .map(|s| cells(s).iter().map(|c| c.ends_with(':')).collect())
                .unwrap_or_default();
            out.push_str("<table>\n<tr>");
            for h in &head {
                out.push_str(&format!("<th>{}</th>", inline(h)));
            }
            out.push_str("</tr>\n");
            i += 2;
            while i < lines.len() && lines[i].trim_start().starts_with('|') {
                out.push_str("<tr>");
                for (j, c) in cells(lines[i]).iter().enumerate() {
                    if aligns.get(j).copied().unwrap_or(false) {
                        out.push_str(&format!("<td class=\"n\">{}</td>", inline(c)));
                    } else {
                        out.push_str(&format!("<td>{}</td>", inline(c)));
                    }
                }
                out.push_str("</tr>\n");
                i += 1;
            }
            out.push_str("</table>\n");
            continue;
        } else if l.trim().is_empty() {
            close_list(&mut out, &mut in_list);
        } else {
            close_list(&mut out, &mut in_list);
            out.push_str(&format!("<p>{}</p>\n", inline(l)));
        }
        i += 1;
    }
    close_list(&mut out, &mut in_list);
    if let Some(k) = section {
        out.push_str(&after_section(k));
    }
    out
}

fn figure_html(f: &Figure) -> String {
    // Drop an XML declaration if a renderer ever emits one: inline SVG is an element.
    let svg = f
        .svg
        .trim_start()
        .strip_prefix("<?xml")
        .and_then(|r| r.split_once("?>").map(|x| x.1))
        .unwrap_or(&f.svg);
    format!(
        "<figure>\n<figcaption>{}</figcaption>\n{}\n</figure>\n",
        escape(&f.caption),
        svg.trim()
    )
}

fn page(title: &str, body: &str) -> String {
    format!(
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n<title>{}</title>\n<style>{STYLE}</style>\n</head>\n<body>\n{body}</body>\n</html>\n",
        escape(title)
    )
}

/// `report.html`: report.md's text and tables, with `figures[k]` (the k-th evaluation's
/// pictures) at the end of the k-th evaluation's section.
pub fn render_report_html(r: &RunReport, figures: &[Vec<Figure>]) -> String {
    let md = render_markdown(r);
    let body = markdown_to_html(&md, &mut |k| {
        figures
            .get(k)
            .map(|fs| fs.iter().map(figure_html).collect())
            .unwrap_or_default()
    });
    page(&format!("driftfuse run: {}", r.pipeline), &body)
}

/// `compare.html`: the chart first, then compare.md's rank matrix and summary.
pub fn render_compare_html(c: &CompareReport, chart_svg: &str) -> String {
    let md = render_compare_markdown(c);
    let fig = figure_html(&Figure {
        caption: "Slope-line B of every strategy on every held-out dataset (log scale, CI bars, best per dataset ringed)".into(),
        svg: chart_svg.to_string(),
    });
    let mut placed = false;
    let body = markdown_to_html(&md, &mut |_| String::new());
    // The chart goes right after the introduction (before the first table).
    let body = match body.find("<table>") {
        Some(at) => {
            placed = true;
            format!("{}{fig}{}", &body[..at], &body[at..])
        }
        None => body,
    };
    let body = if placed { body } else { format!("{body}{fig}") };
    page(
        &format!("driftfuse compare: {}", c.pipelines.join(", ")),
        &body,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tables_headings_and_figures_convert() {
        let md =
            "# T\n\nintro `x<y`\n\n## one\n\n| a | b |\n|---|---:|\n| 1 | 2 |\n\n## two\n- item\n";
        let html = markdown_to_html(md, &mut |k| format!("<i>fig{k}</i>"));
        assert!(html.contains("<h1>T</h1>"));
        assert!(html.contains("<code>x&lt;y</code>"));
        assert!(html.contains("<td class=\"n\">2</td>"));
        let one = html.find("<h2>one</h2>").unwrap_or(0);
        let f0 = html.find("<i>fig0</i>").unwrap_or(0);
        let two = html.find("<h2>two</h2>").unwrap_or(0);
        assert!(one < f0 && f0 < two, "{html}");
        assert!(html.contains("<li>item</li>") && html.ends_with("<i>fig1</i>"));
    }
}
