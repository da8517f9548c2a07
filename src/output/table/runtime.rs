//! `muv report --runtime`: what each run cost (the loop's wall time, µs per sample, the real-time
//! factor, the transport's round trips, jitter and misses) in one line per run directory, and the
//! median over the repetitions of one label, so that a benchmark's "median of N" is muv's.
//!
//! A run's label is its directory's name without a trailing `-<digits>`, the repetition number
//! (`sim-1`, `sim-2` → `sim`; `pack4-3` → `pack4`; `fleet-16-2` → `fleet-16`): the runs of one
//! label are listed together, in the order of the label's first run, and followed by their
//! median row when there are several.

use crate::report::{Report, RunMode};

/// What a line of the runtime table says of one run, or of the median of a label's runs: every
/// number as a float so that a median row has the same fields (a median of counts may be a
/// half).
#[derive(Debug, Clone, PartialEq)]
pub struct RuntimeRow {
    /// The run directory's name; for a median row, the label of its runs.
    pub name: String,
    /// For a median row, how many runs it is the median of; `None` for a run's own line.
    pub median_of: Option<usize>,
    /// The scenario's name (`mixed` in a median row over several).
    pub scenario: String,
    /// The law the followers ran (`mixed` likewise).
    pub controller: String,
    /// `sim`, `lockstep` or `realtime` (`mixed` likewise).
    pub mode: String,
    /// Followers of the fleet.
    pub followers: f64,
    /// Samples run.
    pub steps: f64,
    /// Wall time of the simulation loop (report.json's `wall_s`: for `muv run`, the physics'
    /// loop; start-up and output excluded), s.
    pub wall_s: f64,
    /// `wall_s / steps`, µs; `None` for a run of no sample.
    pub us_per_sample: Option<f64>,
    /// Simulated time over `wall_s` (report.json's `realtime_factor`).
    pub realtime_factor: f64,
    /// `muv run` only: wall time of the whole command, start-up and gathering included, s.
    pub launcher_wall_s: Option<f64>,
    /// `muv run` only: from publishing a sample's states to its last step-done, µs: p50, p99, max.
    pub round_trip_us: Option<[f64; 3]>,
    /// Real time only: lateness of each sample's start against the schedule, µs: p50, p99, max.
    pub jitter_us: Option<[f64; 3]>,
    /// Real time only: samples whose commands were not all in by the deadline.
    pub deadline_misses: Option<f64>,
    /// Real time only: commands applied after the sample they were computed for.
    pub late_commands: Option<f64>,
    /// `muv run` only: command sequence numbers the monitor never saw.
    pub sequence_gaps: Option<f64>,
    /// `muv run` only: wall time from each planned kill to its detection, ms (a median row: the
    /// median of all its runs' detections, one number).
    pub detection_ms: Vec<f64>,
}

/// What crossed between a run's host and one of its agents (`runtime.hosts`), per second of the
/// run's loop, or the median of a label's runs for that agent.
#[derive(Debug, Clone, PartialEq)]
pub struct AgentRow {
    /// The run directory's name; for a median row, the label of its runs.
    pub name: String,
    /// For a median row, how many runs it is the median of; `None` for a run's own line.
    pub median_of: Option<usize>,
    /// The agent's name (`--place IDS@NAME`).
    pub agent: String,
    /// Its host's name (`mixed` in a median row over several).
    pub host: String,
    /// The followers it ran, comma-separated (`mixed` likewise).
    pub followers: String,
    /// From sending a sample to the last of the agent's followers' step-done, µs: p50, p99, max.
    pub round_trip_us: [f64; 3],
    /// Real time only: samples whose answers from this agent took longer than a sample period.
    pub deadline_misses: Option<f64>,
    /// Messages to and from the agent over the run's `wall_s`, per s.
    pub messages_per_s: f64,
    /// Their bytes over `wall_s`, kB/s (10³ bytes).
    pub kb_per_s: f64,
}

/// The runtime table of several runs: a line per run, a median line per label of several runs,
/// and the same for the agents of runs that had followers on other hosts.
#[derive(Debug, Clone, PartialEq)]
pub struct RuntimeTable {
    /// The runs' lines and the medians, in the order printed.
    pub rows: Vec<RuntimeRow>,
    /// The agents' lines and their medians (empty when no run had followers on agents).
    pub agents: Vec<AgentRow>,
}

/// The label of a run directory named `name`: the name without a trailing `-<digits>` (the
/// repetition number of a benchmark's runs), else the whole name.
pub fn label(name: &str) -> &str {
    match name.rsplit_once('-') {
        Some((head, rep)) if !head.is_empty() && !rep.is_empty() && rep.bytes().all(|b| b.is_ascii_digit()) => head,
        _ => name,
    }
}

/// The median of `values` (the mean of the middle two of an even count); `None` when empty.
pub fn median(values: impl IntoIterator<Item = f64>) -> Option<f64> {
    let mut v: Vec<f64> = values.into_iter().collect();
    v.sort_by(f64::total_cmp);
    let n = v.len();
    match n {
        0 => None,
        _ if n % 2 == 1 => Some(v[n / 2]),
        _ => Some(0.5 * (v[n / 2 - 1] + v[n / 2])),
    }
}

/// `runs` grouped by label, the labels in the order of their first run, each group's runs in
/// the order given.
fn groups<'a>(runs: &'a [(String, &'a Report)]) -> Vec<(&'a str, Vec<&'a (String, &'a Report)>)> {
    let mut out: Vec<(&str, Vec<&(String, &Report)>)> = Vec::new();
    for run in runs {
        let l = label(&run.0);
        match out.iter_mut().find(|(g, _)| *g == l) {
            Some((_, members)) => members.push(run),
            None => out.push((l, vec![run])),
        }
    }
    out
}

/// What every one of `values` is, or `mixed`.
fn common(values: impl IntoIterator<Item = String>) -> String {
    let mut it = values.into_iter();
    let first = it.next().unwrap_or_default();
    if it.all(|v| v == first) { first } else { "mixed".into() }
}

/// The median of each of three numbers over the `Some`s of `values`; `None` when there are none.
fn median3(values: &[Option<[f64; 3]>]) -> Option<[f64; 3]> {
    let some: Vec<[f64; 3]> = values.iter().flatten().copied().collect();
    let at = |i: usize| median(some.iter().map(|v| v[i]));
    Some([at(0)?, at(1)?, at(2)?])
}

impl RuntimeRow {
    /// The line of the run `report` whose directory is named `name`.
    pub fn of_run(name: &str, report: &Report) -> RuntimeRow {
        let rt = report.runtime.as_ref();
        let realtime = report.mode == RunMode::Realtime;
        let steps = report.steps as f64;
        RuntimeRow {
            name: name.to_string(),
            median_of: None,
            scenario: report.scenario.clone(),
            controller: report.controller.to_string(),
            mode: report.mode.to_string(),
            followers: report.followers.len() as f64,
            steps,
            wall_s: report.wall_s,
            us_per_sample: (report.steps > 0).then(|| report.wall_s / steps * 1e6),
            realtime_factor: report.realtime_factor,
            launcher_wall_s: rt.map(|r| r.launcher_wall_s),
            round_trip_us: rt.map(|r| r.round_trip_us),
            jitter_us: rt.filter(|_| realtime).map(|r| r.jitter_us),
            deadline_misses: realtime.then_some(report.deadline_misses as f64),
            late_commands: rt.filter(|_| realtime).map(|r| r.late_commands as f64),
            sequence_gaps: rt.map(|r| r.sequence_gaps as f64),
            detection_ms: rt.map_or_else(Vec::new, |r| r.detection_ms.clone()),
        }
    }

    /// The median line of `rows` (the lines of one label's runs), named `label`: each number
    /// the median over the runs that have it.
    pub fn median_of(label: &str, rows: &[RuntimeRow]) -> RuntimeRow {
        let med = |f: fn(&RuntimeRow) -> Option<f64>| median(rows.iter().filter_map(f));
        RuntimeRow {
            name: label.to_string(),
            median_of: Some(rows.len()),
            scenario: common(rows.iter().map(|r| r.scenario.clone())),
            controller: common(rows.iter().map(|r| r.controller.clone())),
            mode: common(rows.iter().map(|r| r.mode.clone())),
            followers: med(|r| Some(r.followers)).unwrap_or(0.0),
            steps: med(|r| Some(r.steps)).unwrap_or(0.0),
            wall_s: med(|r| Some(r.wall_s)).unwrap_or(0.0),
            us_per_sample: med(|r| r.us_per_sample),
            realtime_factor: med(|r| Some(r.realtime_factor)).unwrap_or(0.0),
            launcher_wall_s: med(|r| r.launcher_wall_s),
            round_trip_us: median3(&rows.iter().map(|r| r.round_trip_us).collect::<Vec<_>>()),
            jitter_us: median3(&rows.iter().map(|r| r.jitter_us).collect::<Vec<_>>()),
            deadline_misses: med(|r| r.deadline_misses),
            late_commands: med(|r| r.late_commands),
            sequence_gaps: med(|r| r.sequence_gaps),
            detection_ms: median(rows.iter().flat_map(|r| r.detection_ms.iter().copied())).into_iter().collect(),
        }
    }
}

impl AgentRow {
    /// The lines of the agents of the run `report` whose directory is named `name`, in the
    /// report's order (none for a run without followers on agents).
    pub fn of_run(name: &str, report: &Report) -> Vec<AgentRow> {
        let realtime = report.mode == RunMode::Realtime;
        let per_s = |x: u64| if report.wall_s > 0.0 { x as f64 / report.wall_s } else { 0.0 };
        let hosts = report.runtime.iter().flat_map(|rt| &rt.hosts);
        hosts
            .map(|h| AgentRow {
                name: name.to_string(),
                median_of: None,
                agent: h.agent.clone(),
                host: h.host.clone(),
                followers: h.followers.iter().map(u32::to_string).collect::<Vec<_>>().join(","),
                round_trip_us: h.round_trip_us,
                deadline_misses: realtime.then_some(h.deadline_misses as f64),
                messages_per_s: per_s(h.messages_to + h.messages_from),
                kb_per_s: per_s(h.bytes_to + h.bytes_from) / 1e3,
            })
            .collect()
    }

    /// The median line of `rows` (one agent's lines over a label's runs), named `label`.
    pub fn median_of(label: &str, rows: &[AgentRow]) -> AgentRow {
        let med = |f: fn(&AgentRow) -> f64| median(rows.iter().map(f)).unwrap_or(0.0);
        AgentRow {
            name: label.to_string(),
            median_of: Some(rows.len()),
            agent: rows.first().map_or_else(String::new, |r| r.agent.clone()),
            host: common(rows.iter().map(|r| r.host.clone())),
            followers: common(rows.iter().map(|r| r.followers.clone())),
            round_trip_us: median3(&rows.iter().map(|r| Some(r.round_trip_us)).collect::<Vec<_>>()).unwrap_or([0.0; 3]),
            deadline_misses: median(rows.iter().filter_map(|r| r.deadline_misses)),
            messages_per_s: med(|r| r.messages_per_s),
            kb_per_s: med(|r| r.kb_per_s),
        }
    }
}

impl RuntimeTable {
    /// The table of `runs` (each report with the name of its run directory, whose label groups
    /// it with its repetitions).
    pub fn new(runs: &[(String, &Report)]) -> RuntimeTable {
        let mut rows = Vec::new();
        let mut agents = Vec::new();
        for (l, members) in groups(runs) {
            let own: Vec<RuntimeRow> = members.iter().map(|(n, r)| RuntimeRow::of_run(n, r)).collect();
            let median = (own.len() > 1).then(|| RuntimeRow::median_of(l, &own));
            rows.extend(own.into_iter().chain(median));
            // The agents of the label's runs, each with its median over the runs it served.
            let all: Vec<AgentRow> = members.iter().flat_map(|(n, r)| AgentRow::of_run(n, r)).collect();
            let mut names: Vec<&str> = Vec::new();
            for a in &all {
                if !names.contains(&a.agent.as_str()) {
                    names.push(&a.agent);
                }
            }
            for agent in names {
                let own: Vec<AgentRow> = all.iter().filter(|a| a.agent == agent).cloned().collect();
                let median = (own.len() > 1).then(|| AgentRow::median_of(l, &own));
                agents.extend(own.into_iter().chain(median));
            }
        }
        RuntimeTable { rows, agents }
    }

    /// The labels of the runs, in the table's order.
    pub fn labels(&self) -> Vec<&str> {
        let mut out: Vec<&str> = Vec::new();
        for r in self.rows.iter().filter(|r| r.median_of.is_none()) {
            let l = label(&r.name);
            if !out.contains(&l) {
                out.push(l);
            }
        }
        out
    }

    /// The median µs per sample of the runs labelled `name` (its run's own for a label of one
    /// run), what `--baseline` divides by; `None` when no run has that label (or no sample).
    pub fn baseline_us(&self, name: &str) -> Option<f64> {
        let runs = self.rows.iter().filter(|r| r.median_of.is_none() && label(&r.name) == name);
        median(runs.filter_map(|r| r.us_per_sample))
    }

    /// The table as Markdown, or with `markdown` false as text in aligned columns (a cell never
    /// holds a space there, so that a shell's `read` splits a line into its cells); the agents'
    /// table under it when some run had followers on agents. `baseline`: a label and its
    /// [`baseline_us`](Self::baseline_us), for a column of each line's µs per sample over it.
    pub fn render(&self, markdown: bool, baseline: Option<(&str, f64)>) -> String {
        let dash = if markdown { "–" } else { "-" };
        let opt = |x: Option<f64>, prec: usize| x.map_or(dash.to_string(), |v| format!("{v:.prec$}"));
        let count = |x: Option<f64>| x.map_or(dash.to_string(), |v| v.to_string());
        let of = |m: Option<usize>| m.map_or(dash.to_string(), |n| n.to_string());
        let mut head: Vec<(&str, &str)> = vec![
            ("run", "run"),
            ("median of", "median_of"),
            ("scenario", "scenario"),
            ("controller", "controller"),
            ("mode", "mode"),
            ("followers", "followers"),
            ("steps", "steps"),
            ("wall s", "wall_s"),
            ("µs per sample", "us_per_sample"),
        ];
        let ratio_head = baseline.map(|(l, _)| (format!("× {l}"), format!("x_{l}")));
        if let Some((md, text)) = &ratio_head {
            head.push((md.as_str(), text.as_str()));
        }
        head.extend([
            ("× real time", "x_realtime"),
            ("launcher s", "launcher_s"),
            ("round trip p50 µs", "rt_p50_us"),
            ("round trip p99 µs", "rt_p99_us"),
            ("round trip max µs", "rt_max_us"),
            ("jitter p50 µs", "jitter_p50_us"),
            ("jitter p99 µs", "jitter_p99_us"),
            ("jitter max µs", "jitter_max_us"),
            ("deadline misses", "deadline_misses"),
            ("late commands", "late_commands"),
            ("sequence gaps", "sequence_gaps"),
            ("detection ms", "detection_ms"),
        ]);
        let mut lines = Vec::new();
        for r in &self.rows {
            let triple = |t: Option<[f64; 3]>, i: usize| opt(t.map(|t| t[i]), 1);
            let detections: Vec<String> = r.detection_ms.iter().map(|d| format!("{d:.1}")).collect();
            let mut cells = vec![
                r.name.clone(),
                of(r.median_of),
                r.scenario.clone(),
                r.controller.clone(),
                r.mode.clone(),
                r.followers.to_string(),
                r.steps.to_string(),
                format!("{:.4}", r.wall_s),
                opt(r.us_per_sample, 2),
            ];
            if let Some((_, base)) = baseline {
                cells.push(opt(r.us_per_sample.map(|u| u / base), 2));
            }
            cells.extend([
                format!("{:.1}", r.realtime_factor),
                opt(r.launcher_wall_s, 3),
                triple(r.round_trip_us, 0),
                triple(r.round_trip_us, 1),
                triple(r.round_trip_us, 2),
                triple(r.jitter_us, 0),
                triple(r.jitter_us, 1),
                triple(r.jitter_us, 2),
                count(r.deadline_misses),
                count(r.late_commands),
                count(r.sequence_gaps),
                if detections.is_empty() { dash.to_string() } else { detections.join(",") },
            ]);
            lines.push((r.median_of.is_some(), cells));
        }
        let mut s = grid(&head, &lines, markdown, 5);
        if !self.agents.is_empty() {
            s += &format!("\nagents (docs/runtime.md §7):\n{}", self.render_agents(markdown));
        }
        s
    }

    /// The agents' table (see [`render`](Self::render)).
    fn render_agents(&self, markdown: bool) -> String {
        let dash = if markdown { "–" } else { "-" };
        let head = [
            ("run", "run"),
            ("median of", "median_of"),
            ("agent", "agent"),
            ("host", "host"),
            ("followers", "followers"),
            ("round trip p50 µs", "rt_p50_us"),
            ("round trip p99 µs", "rt_p99_us"),
            ("round trip max µs", "rt_max_us"),
            ("deadline misses", "deadline_misses"),
            ("messages/s", "messages_per_s"),
            ("kB/s", "kB_per_s"),
        ];
        let lines: Vec<(bool, Vec<String>)> = self
            .agents
            .iter()
            .map(|a| {
                let cells = vec![
                    a.name.clone(),
                    a.median_of.map_or(dash.to_string(), |n| n.to_string()),
                    a.agent.clone(),
                    a.host.clone(),
                    a.followers.clone(),
                    format!("{:.1}", a.round_trip_us[0]),
                    format!("{:.1}", a.round_trip_us[1]),
                    format!("{:.1}", a.round_trip_us[2]),
                    a.deadline_misses.map_or(dash.to_string(), |v| v.to_string()),
                    format!("{:.0}", a.messages_per_s),
                    format!("{:.1}", a.kb_per_s),
                ];
                (a.median_of.is_some(), cells)
            })
            .collect();
        grid(&head, &lines, markdown, 5)
    }
}

/// `lines` (each flagged when it is a median line) under `head` (each column's Markdown and
/// text header) as a Markdown table, median lines' names in bold; or as text, each column as
/// wide as its widest cell, the first `left` columns aligned left and the numbers right, and a
/// space within a cell (a directory's name) written `_`, so that a line splits into its cells.
fn grid(head: &[(&str, &str)], lines: &[(bool, Vec<String>)], markdown: bool, left: usize) -> String {
    if markdown {
        let mut s = format!("| {} |\n", head.iter().map(|h| h.0).collect::<Vec<_>>().join(" | "));
        let rule: Vec<&str> = (0..head.len()).map(|i| if i < left { "---" } else { "---:" }).collect();
        s += &format!("|{}|\n", rule.join("|"));
        for (median, cells) in lines {
            let mut cells = cells.clone();
            if *median {
                cells[0] = format!("**{}**", cells[0]);
            }
            s += &format!("| {} |\n", cells.join(" | "));
        }
        return s;
    }
    let unspaced = |c: &str| c.replace(char::is_whitespace, "_");
    let head: Vec<String> = head.iter().map(|h| unspaced(h.1)).collect();
    let lines: Vec<Vec<String>> = lines.iter().map(|(_, c)| c.iter().map(|c| unspaced(c)).collect()).collect();
    let width = |i: usize| {
        let cells = lines.iter().map(|c| c[i].chars().count());
        cells.chain([head[i].chars().count()]).max().unwrap_or(0)
    };
    let widths: Vec<usize> = (0..head.len()).map(width).collect();
    let line = |cells: Vec<&str>| {
        let padded: Vec<String> = cells
            .iter()
            .enumerate()
            .map(|(i, c)| if i < left { format!("{c:<w$}", w = widths[i]) } else { format!("{c:>w$}", w = widths[i]) })
            .collect();
        padded.join("  ").trim_end().to_string() + "\n"
    };
    let mut s = line(head.iter().map(String::as_str).collect());
    for cells in &lines {
        s += &line(cells.iter().map(String::as_str).collect());
    }
    s
}

#[cfg(test)]
mod tests {
    use super::{label, median};

    #[test]
    fn labels_drop_the_repetition_number() {
        assert_eq!(label("sim-1"), "sim");
        assert_eq!(label("fleet-16-12"), "fleet-16");
        assert_eq!(label("pack4"), "pack4");
        assert_eq!(label("run-"), "run-");
        assert_eq!(label("-3"), "-3");
        assert_eq!(label("helix-x"), "helix-x");
    }

    #[test]
    fn medians_of_odd_and_even_counts() {
        assert_eq!(median([3.0, 1.0, 2.0]), Some(2.0));
        assert_eq!(median([4.0, 1.0, 3.0, 2.0]), Some(2.5));
        assert_eq!(median([]), None);
    }
}
