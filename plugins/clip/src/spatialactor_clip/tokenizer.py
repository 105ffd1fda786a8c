"""Offline CLIP tokenizer: transformers' ``CLIPTokenizer`` built from OpenAI's vendored BPE merges.

The vocabulary is derived exactly as OpenAI's ``simple_tokenizer.py`` derives it: the 256 byte
symbols of the byte-level unicode mapping, the same symbols with ``</w>`` appended, one token per
merge (merges are lines ``1 .. 48894`` of the BPE file), then ``<|startoftext|>`` (49406) and
``<|endoftext|>`` (49407). Nothing is downloaded.
"""

from __future__ import annotations

import gzip
import json
from functools import lru_cache
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # pragma: no cover - annotations only
    from transformers import CLIPTokenizer

__all__ = [
    "BOS_TOKEN",
    "BPE_FILE",
    "EOS_TOKEN",
    "NUM_MERGES",
    "VOCAB_SIZE",
    "bytes_to_unicode",
    "clip_tokenizer",
    "clip_vocab_and_merges",
    "write_vocab_files",
]

BPE_FILE = "bpe_simple_vocab_16e6.txt.gz"
NUM_MERGES = 49152 - 256 - 2
BOS_TOKEN, EOS_TOKEN = "<|startoftext|>", "<|endoftext|>"
VOCAB_SIZE = 2 * 256 + NUM_MERGES + 2  # 49408


def bytes_to_unicode() -> dict[int, str]:
    """GPT-2's reversible byte -> printable-unicode table (printable bytes map to themselves)."""
    printable = [*range(ord("!"), ord("~") + 1), *range(ord("¡"), ord("¬") + 1), *range(ord("®"), ord("ÿ") + 1)]
    table = {b: chr(b) for b in printable}  # insertion order matters: it fixes the first 256 ids
    others = [b for b in range(256) if b not in table]
    table.update({b: chr(256 + n) for n, b in enumerate(others)})
    return table


@lru_cache(maxsize=1)
def clip_vocab_and_merges() -> tuple[dict[str, int], tuple[tuple[str, str], ...]]:
    """CLIP's token -> id table and its BPE merges, in rank order, from the vendored BPE file."""
    raw = resources.files("spatialactor_clip").joinpath("assets").joinpath(BPE_FILE).read_bytes()
    lines = gzip.decompress(raw).decode("utf-8").split("\n")
    merges = tuple(tuple(line.split()) for line in lines[1 : NUM_MERGES + 1])
    if len(merges) != NUM_MERGES or any(len(m) != 2 for m in merges):
        raise ValueError(f"{BPE_FILE}: expected {NUM_MERGES} merges of two symbols each")
    units = list(bytes_to_unicode().values())
    tokens = [*units, *(u + "</w>" for u in units), *("".join(m) for m in merges), BOS_TOKEN, EOS_TOKEN]
    return {tok: i for i, tok in enumerate(tokens)}, merges  # type: ignore[return-value]


def write_vocab_files(directory: str | Path) -> tuple[Path, Path]:
    """Write the vocabulary in the Hugging Face layout (``vocab.json``, ``merges.txt``) to ``directory``.

    Returns:
        The paths of ``vocab.json`` and ``merges.txt``.
    """
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    vocab, merges = clip_vocab_and_merges()
    vocab_file, merges_file = directory / "vocab.json", directory / "merges.txt"
    vocab_file.write_text(json.dumps(vocab, ensure_ascii=False), encoding="utf-8")
    merges_file.write_text("#version: 0.2\n" + "\n".join(" ".join(m) for m in merges) + "\n", encoding="utf-8")
    return vocab_file, merges_file


def clip_tokenizer() -> CLIPTokenizer:
    """A new transformers ``CLIPTokenizer`` over the vendored vocabulary (pads with ``<|endoftext|>``)."""
    from transformers import CLIPTokenizer

    vocab, merges = clip_vocab_and_merges()
    return CLIPTokenizer(vocab=dict(vocab), merges=list(merges))
