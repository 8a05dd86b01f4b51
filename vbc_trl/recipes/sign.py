"""``vbc-sign``: make a signing key, sign checkpoints with it, check their signatures.

    vbc-sign --new-key $HOME/.config/vbc-trl/signing.key       # a fresh random key (mode 0600)
    vbc-sign --key $HOME/.config/vbc-trl/signing.key runs/<run>/checkpoints/*.ckpt
    vbc-sign --key $HOME/.config/vbc-trl/signing.key --check shared.ckpt

A signature is an HMAC-SHA256 of the checkpoint's integrity record under the key
(``vbc_trl.store.signing``); training writes it itself with ``checkpoint.signing_key=FILE``, and
``--require-signature`` (evaluate, export) or ``checkpoint.require_signature=true`` (resume)
refuse a checkpoint without a valid one (docs/security.md). Each checkpoint is verified
before it is signed, and replaced atomically. A bad key file or checkpoint is one line on
stderr and exit code 2.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence

from ..runs.cli import ArgumentParser, fail, show


def parse_args(argv: Sequence[str] | None):
    p = ArgumentParser(prog="vbc-sign", description="Make a signing key, sign checkpoints with it, or check "
                       "their signatures (HMAC-SHA256).")
    p.add_argument("checkpoints", nargs="*", metavar="CKPT", help="vbc-trl checkpoints (.ckpt)")
    p.add_argument("--new-key", default=None, metavar="FILE", help="write a fresh random key to FILE (must not exist)")
    p.add_argument("--key", default=None, metavar="FILE", help="the key file to sign or check with")
    p.add_argument("--check", action="store_true", help="check the signatures instead of signing")
    args = p.parse_args(argv)
    if bool(args.new_key) == bool(args.key) or (args.key and not args.checkpoints):
        p.error("give --new-key FILE, or --key FILE and one or more checkpoints")
    return args


def main(argv: Sequence[str] | None = None) -> int:
    from ..store import options
    from ..store.checkpoint_archive import CheckpointDamaged, sign_existing, verify
    from ..store.signing import SignatureError, key_id, new_key

    args = parse_args(argv)
    try:
        if args.new_key:
            path = new_key(args.new_key)
            show(f"wrote a new key to {path} (key id {key_id(options.signing_key(path, '--new-key'))})")
            return 0
        key = options.signing_key(args.key, "--key")
        for checkpoint in args.checkpoints:
            if args.check:
                verify(checkpoint, (), key=key)
            else:
                sign_existing(checkpoint, key)
            show(f"{'signature matches' if args.check else 'signed'}: {checkpoint} (key id {key_id(key)})")
    except (SignatureError, CheckpointDamaged, options.OptionError) as err:
        fail(str(err))
    return 0


if __name__ == "__main__":
    sys.exit(main())
