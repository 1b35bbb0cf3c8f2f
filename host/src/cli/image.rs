//! `vlca image`: keys and signatures for the bootloader's signed updates.
//!
//! `keygen` writes a key pair, `sign` signs a sealed image ELF, `verify` checks a signature
//! (`vlca_host::image_sign` has the format; docs/flashing.md, "Update keys", the key
//! handling). A bad image or signature exits with `CHECK` (7), a file problem with `FILE` (4).

use std::path::PathBuf;

use anyhow::Result;
use clap::{Args, Subcommand};
use vlca_host::error::exit;
use vlca_host::image_sign::{self as sign, SignError};
use vlca_host::HostError;

use super::{print_json, Ctx};

/// `vlca image` subcommands.
#[derive(Subcommand, Debug, Clone)]
pub enum ImageCommand {
    /// Create an Ed25519 key pair: DIR/update-key.sec (secret, owner-only) and
    /// DIR/update-key.pub (the bootloader's key file). Never overwrites a key.
    Keygen {
        /// Directory for the two key files (created if missing).
        #[arg(long)]
        out: PathBuf,
    },
    /// Sign a sealed image ELF: writes the 64-byte signature over the SHA-512 of its flash
    /// contents, the form embassy-boot verifies.
    Sign(SignArgs),
    /// Check a signature against an image and a public key.
    Verify(VerifyArgs),
}

/// Arguments of `vlca image sign`.
#[derive(Args, Debug, Clone)]
pub struct SignArgs {
    /// The sealed image ELF (`build-all.sh` or `vlca flash --seal` sealed it).
    pub image: PathBuf,
    /// The secret key file (`update-key.sec`).
    #[arg(long)]
    pub key: PathBuf,
    /// Where to write the signature (64 raw bytes).
    #[arg(short, long)]
    pub out: PathBuf,
}

/// Arguments of `vlca image verify`.
#[derive(Args, Debug, Clone)]
pub struct VerifyArgs {
    /// The sealed image ELF.
    pub image: PathBuf,
    /// The public key file (`update-key.pub`).
    #[arg(long = "pub")]
    pub public: PathBuf,
    /// The signature file `vlca image sign` wrote.
    #[arg(long)]
    pub sig: PathBuf,
}

/// A signing error as the CLI's error, with its exit code.
fn host_error(e: SignError) -> HostError {
    if e.is_check() {
        HostError::Check(e.to_string())
    } else {
        let path = match &e {
            SignError::Io { path, .. } | SignError::BadFile { path, .. } => path.clone(),
            SignError::Exists(path) => path.clone(),
            _ => PathBuf::new(),
        };
        HostError::File {
            path: path.display().to_string(),
            reason: match e {
                SignError::Io { cause, .. } => cause.to_string(),
                other => other.to_string(),
            },
        }
    }
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// Runs `vlca image`.
pub fn run(ctx: &Ctx, cmd: ImageCommand) -> Result<i32> {
    match cmd {
        ImageCommand::Keygen { out } => {
            let files = sign::keygen(&out).map_err(host_error)?;
            let public = sign::read_public_key(&files.public).map_err(host_error)?;
            if ctx.json {
                print_json(&serde_json::json!({
                    "secret_key": files.secret,
                    "public_key": files.public,
                    "public_key_hex": hex(public.as_bytes()),
                }));
            } else {
                println!(
                    "secret key {} (keep it off the repository)",
                    files.secret.display()
                );
                println!(
                    "public key {} ({})",
                    files.public.display(),
                    hex(public.as_bytes())
                );
            }
        }
        ImageCommand::Sign(a) => {
            let key = sign::read_secret_key(&a.key).map_err(host_error)?;
            let (header, update) = sign::update_bytes(&a.image).map_err(host_error)?;
            let signature = sign::sign(&update, &key);
            // Checked before it is written: a signature that fails here never leaves the host.
            sign::verify(&update, &key.verifying_key(), &signature).map_err(host_error)?;
            std::fs::write(&a.out, signature.to_bytes()).map_err(|e| HostError::File {
                path: a.out.display().to_string(),
                reason: e.to_string(),
            })?;
            report(
                ctx,
                "signed",
                &header,
                &update,
                &signature.to_bytes(),
                &a.out,
            );
        }
        ImageCommand::Verify(a) => {
            let key = sign::read_public_key(&a.public).map_err(host_error)?;
            let signature = sign::read_signature(&a.sig).map_err(host_error)?;
            let (header, update) = sign::update_bytes(&a.image).map_err(host_error)?;
            sign::verify(&update, &key, &signature).map_err(host_error)?;
            report(
                ctx,
                "signature ok",
                &header,
                &update,
                &signature.to_bytes(),
                &a.sig,
            );
        }
    }
    Ok(exit::OK)
}

fn report(
    ctx: &Ctx,
    what: &str,
    header: &vlca_image::Header,
    update: &[u8],
    signature: &[u8],
    file: &std::path::Path,
) {
    let digest = sign::digest(update);
    if ctx.json {
        print_json(&serde_json::json!({
            "result": what,
            "chip": header.chip.name(),
            "length": update.len(),
            "sha512": hex(&digest),
            "signature": hex(signature),
            "signature_file": file,
        }));
    } else {
        println!(
            "{what}: {} image, {} bytes, sha512 {}…, signature {}",
            header.chip,
            update.len(),
            &hex(&digest)[..16],
            file.display()
        );
    }
}
