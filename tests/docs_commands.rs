//! Every `scve ...` command quoted in README.md and docs/*.md names a subcommand that
//! exists and only flags that subcommand takes; a command written out in full (no
//! placeholders such as `CKPT` or `HxW`, no `[optional]` parts or `a|b` choices) parses as
//! it stands. A renamed flag or command then fails here, naming the file and line.

use clap::{CommandFactory, Parser};

/// `(file, line, command)` of every quoted command: inline code spans and the lines of
/// fenced blocks that begin with `scve ` or `cargo run --release -- `.
fn quoted_commands() -> Vec<(String, usize, String)> {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut files = vec![root.join("README.md")];
    let mut docs: Vec<_> = std::fs::read_dir(root.join("docs"))
        .expect("docs/")
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|x| x == "md"))
        .collect();
    docs.sort();
    files.extend(docs);
    let mut out = Vec::new();
    for file in files {
        let text = std::fs::read_to_string(&file).unwrap();
        let name = file.strip_prefix(root).unwrap().display().to_string();
        // fenced blocks line by line; elsewhere inline code spans, which may wrap a line
        let (mut fenced, mut prose) = (false, Vec::new());
        for (n, line) in text.lines().enumerate() {
            if line.trim_start().starts_with("```") {
                fenced = !fenced;
            } else if fenced {
                push_command(&mut out, &name, n + 1, line);
            } else {
                prose.extend(line.chars().map(|c| (c, n + 1)).chain([(' ', n + 1)]));
            }
        }
        let mut span: Option<(usize, String)> = None;
        for (c, n) in prose {
            match (&mut span, c) {
                (None, '`') => span = Some((n, String::new())),
                (Some((start, code)), '`') => {
                    push_command(&mut out, &name, *start, code);
                    span = None;
                }
                (Some((_, code)), c) => code.push(c),
                (None, _) => {}
            }
        }
    }
    out
}

/// Records `code` when it is a command: `scve ...` or `cargo run --release -- ...`.
fn push_command(out: &mut Vec<(String, usize, String)>, file: &str, line: usize, code: &str) {
    let c = code.split_whitespace().collect::<Vec<_>>().join(" ");
    let cmd = c.strip_prefix("cargo run --release -- ").map(|r| format!("scve {r}"));
    if let Some(cmd) = cmd.or_else(|| c.starts_with("scve ").then(|| c.clone())) {
        out.push((file.to_string(), line, cmd));
    }
}

/// A token is a placeholder or a shape of the syntax, not literal input.
fn is_literal(cmd: &str) -> bool {
    !cmd.contains(['[', ']', '|', '<', '>']) && !cmd.contains("...") && !cmd.chars().any(|c| c.is_ascii_uppercase())
}

#[test]
fn every_quoted_command_names_real_subcommands_and_flags() {
    let cli = scve::cli::Cli::command();
    let globals: Vec<String> = cli.get_arguments().filter_map(|a| a.get_long().map(String::from)).collect();
    let commands = quoted_commands();
    assert!(commands.len() > 40, "the docs quote commands: found only {}", commands.len());
    let mut bad = Vec::new();
    let mut parsed = 0;
    for (file, line, cmd) in &commands {
        let tokens: Vec<&str> = cmd.split_whitespace().collect();
        // the first word after `scve` that is not a flag or a flag's value names the command
        let Some(sub) =
            tokens[1..].iter().find(|t| t.chars().all(|c| c.is_ascii_lowercase() || c == '-') && !t.starts_with('-'))
        else {
            continue;
        };
        let Some(sc) = cli.find_subcommand(sub) else {
            bad.push(format!("{file}:{line}: `{cmd}`: no subcommand `{sub}`"));
            continue;
        };
        let longs: Vec<String> = sc
            .get_arguments()
            .flat_map(|a| a.get_long().into_iter().chain(a.get_all_aliases().into_iter().flatten()))
            .map(String::from)
            .chain(globals.iter().cloned())
            .chain(["help".to_string()])
            .collect();
        for t in &tokens {
            let Some(flag) = t.strip_prefix("--") else { continue };
            let flag = flag.split('=').next().unwrap().trim_end_matches([',', ')', ']', '.', ';', ':']);
            if !flag.is_empty() && !longs.iter().any(|l| l == flag) {
                bad.push(format!("{file}:{line}: `{cmd}`: `scve {sub}` has no --{flag}"));
            }
        }
        // a bare `scve train` names the command; one with arguments is meant to be run
        if tokens.len() > 2 && is_literal(cmd) && !cmd.contains("--help") {
            match scve::cli::Cli::try_parse_from(tokens.iter().copied()) {
                Ok(_) => parsed += 1,
                Err(e) => bad.push(format!("{file}:{line}: `{cmd}` does not parse: {}", e.kind())),
            }
        }
    }
    assert!(bad.is_empty(), "{} quoted commands are wrong:\n{}", bad.len(), bad.join("\n"));
    assert!(parsed >= 5, "only {parsed} commands were written out in full");
}
