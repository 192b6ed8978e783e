//! `fetchrl config`: the `config.toml` a run would get, or (`--list`) the reference of every field.

use anyhow::Result;
use clap::Args;

#[derive(Args)]
pub struct ConfigArgs {
    /// Print the reference of every field (docs/configuration.md) instead.
    #[arg(long)]
    pub list: bool,
    #[command(flatten)]
    pub spec: crate::train_cmd::RunSpec,
}

pub fn run(args: ConfigArgs) -> Result<()> {
    if args.list {
        print!("{}", train_config::reference::markdown());
        return Ok(());
    }
    let cfg = crate::train_cmd::resolve_run(&args.spec, crate::train_cmd::cores())?;
    print!("{}", cfg.to_toml());
    Ok(())
}
