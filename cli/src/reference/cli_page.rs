//! `cli.md`: every `egtqc` subcommand, recursively, and every flag with its help, default
//! and possible values, read from clap's `Command` tree (what `--help` prints from), then the
//! node binaries' flags the same way.

use clap::{Arg, ArgAction, Command, CommandFactory};

use super::markdown::{cell, code, generated_note, table};

/// The page.
pub fn render() -> String {
    let mut out = String::from("# The `egtqc` command line\n\n");
    out.push_str(&generated_note());
    out.push_str(
        "Every command takes `-h` (short help) and `--help` (this text, and more). The node \
         binaries, [further down](#the-node-binaries), take ROS arguments after `--ros-args` \
         as well: their [parameters](parameters.md) and remaps.\n\n",
    );
    let mut root = crate::Cli::command();
    root.build();
    let mut commands = Vec::new();
    collect(&root, &mut commands);
    out.push_str("## Commands\n\n");
    for cmd in &commands {
        let depth = cmd.get_bin_name().unwrap_or("").split(' ').count();
        let indent = "  ".repeat(depth.saturating_sub(2));
        let about = cmd.get_about().map(|a| a.to_string()).unwrap_or_default();
        out.push_str(&format!(
            "{indent}- [`{}`](#{}): {}\n",
            name(cmd),
            anchor(cmd),
            cell(&about)
        ));
    }
    out.push('\n');
    for cmd in &commands {
        out.push_str(&command_section(cmd, "##"));
    }
    out.push_str("## The node binaries\n\n");
    for mut cmd in node_binaries() {
        cmd.build();
        out.push_str(&command_section(&cmd, "###"));
    }
    out
}

/// The node binaries' command lines (their parameters are on the parameters page).
fn node_binaries() -> Vec<Command> {
    vec![
        egtqc_node::cli::PolicyCli::command(),
        egtqc_node::cli::LearnerCli::command(),
        sim_bridge::cli::BridgeCli::command(),
    ]
}

/// `cmd` and its visible subcommands, depth first (the `help` subcommand left out).
fn collect<'a>(cmd: &'a Command, out: &mut Vec<&'a Command>) {
    for sub in cmd.get_subcommands() {
        if sub.is_hide_set() || sub.get_name() == "help" {
            continue;
        }
        out.push(sub);
        collect(sub, out);
    }
}

/// `egtqc bag eval`: the command as typed.
fn name(cmd: &Command) -> String {
    cmd.get_bin_name().unwrap_or(cmd.get_name()).to_string()
}

/// The anchor of its section's heading (`egtqc bag eval` → `egtqc-bag-eval`).
fn anchor(cmd: &Command) -> String {
    name(cmd).replace(' ', "-")
}

/// A command's section: heading, description, usage, subcommands and the table of its
/// arguments.
fn command_section(cmd: &Command, level: &str) -> String {
    let mut out = format!("{level} {}\n\n", name(cmd));
    let about = cmd
        .get_long_about()
        .or(cmd.get_about())
        .map(|a| a.to_string())
        .unwrap_or_default();
    if !about.is_empty() {
        out.push_str(&paragraphs(&about));
    }
    let usage = cmd.clone().render_usage().to_string();
    let usage = usage.trim().trim_start_matches("Usage:").trim();
    out.push_str(&format!("```text\n{usage}\n```\n\n"));
    let subs: Vec<&Command> = cmd
        .get_subcommands()
        .filter(|s| !s.is_hide_set() && s.get_name() != "help")
        .collect();
    if !subs.is_empty() {
        let rows: Vec<Vec<String>> = subs
            .iter()
            .map(|s| {
                let about = s.get_about().map(|a| a.to_string()).unwrap_or_default();
                vec![
                    format!("[`{}`](#{})", s.get_name(), anchor(s)),
                    cell(&about),
                ]
            })
            .collect();
        out.push_str(&table(&["subcommand", "what it does"], &rows));
        out.push('\n');
    }
    let rows: Vec<Vec<String>> = cmd
        .get_arguments()
        .filter(|a| !a.is_hide_set() && !matches!(a.get_id().as_str(), "help" | "version"))
        .map(argument_row)
        .collect();
    if !rows.is_empty() {
        out.push_str(&table(
            &["argument", "description", "default", "values"],
            &rows,
        ));
        out.push('\n');
    }
    if let Some(after) = cmd.get_after_long_help().or(cmd.get_after_help()) {
        out.push_str(&format!(
            "```text\n{}\n```\n\n",
            after.to_string().trim_end()
        ));
    }
    out
}

/// Text of a help paragraph as markdown paragraphs (line breaks inside one kept as spaces).
fn paragraphs(text: &str) -> String {
    text.trim()
        .split("\n\n")
        .map(|p| format!("{}\n\n", cell(p)))
        .collect()
}

/// One row: how it is written, its help, its default and its possible values.
fn argument_row(arg: &Arg) -> Vec<String> {
    let help = arg
        .get_long_help()
        .or(arg.get_help())
        .map(|h| h.to_string())
        .unwrap_or_default();
    let mut help = cell(&help);
    if arg.is_required_set() {
        help = if help.is_empty() {
            "required".into()
        } else {
            format!("{help} (required)")
        };
    }
    let takes_value = arg.get_action().takes_values();
    let default = if takes_value {
        let values: Vec<String> = arg
            .get_default_values()
            .iter()
            .map(|v| v.to_string_lossy().into_owned())
            .collect();
        code(&values.join(","))
    } else {
        "—".to_string()
    };
    let values: Vec<String> = if takes_value {
        arg.get_possible_values()
            .iter()
            .filter(|v| !v.is_hide_set())
            .map(|v| match v.get_help() {
                Some(h) => format!("{}: {}", code(v.get_name()), cell(&h.to_string())),
                None => code(v.get_name()),
            })
            .collect()
    } else {
        Vec::new()
    };
    let values = if values.is_empty() {
        "—".to_string()
    } else {
        values.join("<br>")
    };
    vec![format!("`{}`", spelling(arg)), help, default, values]
}

/// `-s, --long <VALUE>`, or `<NAME>` for a positional, `--flag` for a switch.
fn spelling(arg: &Arg) -> String {
    let value_names: Vec<String> = arg
        .get_value_names()
        .map(|names| names.iter().map(|n| format!("<{n}>")).collect())
        .unwrap_or_else(|| vec![format!("<{}>", arg.get_id().as_str().to_uppercase())]);
    let value = value_names.join(" ");
    let repeated = matches!(arg.get_action(), ArgAction::Append)
        || arg.get_num_args().is_some_and(|r| r.max_values() > 1);
    let dots = if repeated { "..." } else { "" };
    if arg.is_positional() {
        return format!("{value}{dots}");
    }
    let mut names = Vec::new();
    if let Some(s) = arg.get_short() {
        names.push(format!("-{s}"));
    }
    if let Some(l) = arg.get_long() {
        names.push(format!("--{l}"));
    }
    let names = names.join(", ");
    if arg.get_action().takes_values() {
        format!("{names} {value}{dots}")
    } else {
        names
    }
}
