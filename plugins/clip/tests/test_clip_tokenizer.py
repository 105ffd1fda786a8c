"""The offline CLIP tokenizer reproduces OpenAI's ids."""

from __future__ import annotations

import gzip
from importlib import resources

import pytest

from spatialactor_clip.tokenizer import (
    BPE_FILE,
    NUM_MERGES,
    VOCAB_SIZE,
    bytes_to_unicode,
    clip_tokenizer,
    clip_vocab_and_merges,
    write_vocab_files,
)

SENTENCES = [
    "pick up the red cube",
    "stack the blue cube on top of the green cube",
    "slide the cube onto the yellow disc!",
    "put the item in the drawer's 2nd slot",
]


def reference_encode(text: str) -> list[int]:
    """An independent greedy BPE in the manner of OpenAI's simple_tokenizer (lower-cased ASCII only)."""
    import regex

    raw = resources.files("spatialactor_clip").joinpath("assets").joinpath(BPE_FILE).read_bytes()
    merges = [tuple(m.split()) for m in gzip.decompress(raw).decode().split("\n")[1 : NUM_MERGES + 1]]
    ranks = {m: i for i, m in enumerate(merges)}
    vocab, _ = clip_vocab_and_merges()
    byte_enc = bytes_to_unicode()
    pat = regex.compile(
        r"""<\|startoftext\|>|<\|endoftext\|>|'s|'t|'re|'ve|'m|'ll|'d|[\p{L}]+|[\p{N}]|[^\s\p{L}\p{N}]+"""
    )
    ids = [vocab["<|startoftext|>"]]
    for piece in pat.findall(" ".join(text.lower().split())):
        word = [byte_enc[b] for b in piece.encode()]
        word[-1] += "</w>"
        while len(word) > 1:
            pairs = [(ranks.get((a, b), 1 << 30), i) for i, (a, b) in enumerate(zip(word, word[1:]))]
            rank, i = min(pairs)
            if rank == 1 << 30:
                break
            word[i : i + 2] = [word[i] + word[i + 1]]
        ids.extend(vocab[w] for w in word)
    return [*ids, vocab["<|endoftext|>"]]


def test_vocabulary_layout() -> None:
    vocab, merges = clip_vocab_and_merges()
    assert len(vocab) == VOCAB_SIZE == 49408
    assert len(merges) == NUM_MERGES
    assert vocab["<|startoftext|>"] == 49406 and vocab["<|endoftext|>"] == 49407
    assert vocab["!"] == 0 and vocab["a</w>"] == 256 + ord("a") - ord("!")


def test_known_clip_ids() -> None:
    tok = clip_tokenizer()
    # The ids every CLIP user has seen (OpenAI's README example).
    assert tok("a photo of a cat")["input_ids"] == [49406, 320, 1125, 539, 320, 2368, 49407]
    assert tok("pick up the red cube")["input_ids"] == [49406, 3142, 705, 518, 736, 11353, 49407]


@pytest.mark.parametrize("text", SENTENCES)
def test_matches_reference_bpe(text: str) -> None:
    assert clip_tokenizer()(text)["input_ids"] == reference_encode(text)


def test_matches_tokenizer_built_from_files(tmp_path) -> None:
    from transformers import CLIPTokenizer

    vocab_file, merges_file = write_vocab_files(tmp_path)
    from_files = CLIPTokenizer(vocab=str(vocab_file), merges=str(merges_file))
    for text in SENTENCES:
        assert from_files(text)["input_ids"] == clip_tokenizer()(text)["input_ids"]


def test_padding_and_mask() -> None:
    enc = clip_tokenizer()(["pick up the red cube"], padding="max_length", max_length=10, truncation=True)
    assert enc["input_ids"][0][:7] == [49406, 3142, 705, 518, 736, 11353, 49407]
    assert enc["attention_mask"][0] == [1] * 7 + [0] * 3
