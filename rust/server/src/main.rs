//! `safemerge-server [--host H] [--port P] [--max-worlds W] [--max-num-envs N]
//! [--max-message-bytes B]`: the dm_env_rpc server, until Ctrl-C or SIGTERM.

use safemerge_server::{run, Config};

const USAGE: &str = "usage: safemerge-server [--host 127.0.0.1] [--port 50051] [--max-worlds 64] \
                     [--max-num-envs 8192] [--max-message-bytes 16777216]";

fn parse(args: &[String]) -> Result<Config, String> {
    let mut c = Config::default();
    let mut it = args.iter();
    while let Some(flag) = it.next() {
        if flag == "-h" || flag == "--help" {
            return Err(USAGE.into());
        }
        let value = it
            .next()
            .ok_or_else(|| format!("{flag} needs a value\n{USAGE}"))?;
        let num = |what: &str| -> Result<usize, String> {
            value
                .parse::<usize>()
                .ok()
                .filter(|&n| n >= 1 || what == "port")
                .ok_or_else(|| format!("invalid value for {flag}: {value:?} (expected {what})"))
        };
        match flag.as_str() {
            "--host" => c.host = value.clone(),
            "--port" => {
                c.port = u16::try_from(num("port")?).map_err(|_| {
                    format!("invalid value for --port: {value} (expected 0..=65535)")
                })?
            }
            "--max-worlds" => c.limits.max_worlds = num("an int >= 1")?,
            "--max-num-envs" => c.limits.max_num_envs = num("an int >= 1")?,
            "--max-message-bytes" => c.limits.max_message_bytes = num("an int >= 1")?,
            _ => return Err(format!("unknown option {flag:?}\n{USAGE}")),
        }
    }
    Ok(c)
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let config = match parse(&args) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("{e}");
            std::process::exit(2);
        }
    };
    let result = run(
        &config,
        |addr| println!("safemerge-server: dm_env_rpc v1 on {addr}"),
        || false,
    );
    if let Err(e) = result {
        eprintln!("safemerge-server: {e}");
        std::process::exit(1);
    }
}
