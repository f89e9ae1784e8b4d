//! `convoy completions SHELL` and `convoy man`: generated from the same clap definitions as
//! the parser, so they cannot drift from it.
use clap::CommandFactory;

use super::args::Cli;
use super::{runtime, Failure};

/// Prints the completion script for `shell`.
pub fn completions(shell: clap_complete::Shell) -> Result<(), Failure> {
    let mut cmd = Cli::command();
    let mut out = std::io::stdout().lock();
    clap_complete::generate(shell, &mut cmd, "convoy", &mut out);
    Ok(())
}

/// Prints the manual page (roff): the command, then a section per subcommand.
pub fn man() -> Result<(), Failure> {
    let cmd = Cli::command();
    let mut page = Vec::new();
    let man = clap_mangen::Man::new(cmd.clone());
    man.render(&mut page)
        .map_err(runtime("cannot render the manual page"))?;
    for sub in cmd.get_subcommands().filter(|s| !s.is_hide_set()) {
        let name = format!("convoy-{}", sub.get_name());
        let sub = sub
            .clone()
            .name(name.clone())
            .bin_name(name.replace('-', " "));
        clap_mangen::Man::new(sub)
            .render(&mut page)
            .map_err(runtime("cannot render the manual page"))?;
    }
    super::emit(&String::from_utf8_lossy(&page));
    Ok(())
}
