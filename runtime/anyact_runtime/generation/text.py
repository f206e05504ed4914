"""The text condition: a pure-Python BERT WordPiece tokenizer and the frozen MiniLM-L6 encoder.

The generator is conditioned on the 384-d sentence vector of ``all-MiniLM-L6-v2`` (BERT +
attention-mask weighted mean pooling + L2 normalisation), exported to ONNX by
``python -m anyact_export.text_encoder --out models/text_encoder``. This module runs that graph
with numpy + onnxruntime only (no torch, no ``transformers``/``tokenizers``).

Tokenisation (:class:`WordPieceTokenizer`) reproduces the Hugging Face fast tokenizer of the
model (``BertNormalizer(clean_text, handle_chinese_chars, lowercase, strip_accents=lowercase)``
+ ``BertPreTokenizer`` + ``WordPiece(unk=[UNK], max_input_chars_per_word=100, '##')`` +
``[CLS] ... [SEP]``), id for id:

1. clean: drop U+0000, U+FFFD and "other" characters (Unicode categories Cc/Cf/Cs/Co/Cn, except
   tab, newline and carriage return); every whitespace character becomes a space;
2. CJK ideographs get a space on both sides (each becomes its own word);
3. strip accents: NFD, then drop nonspacing marks (Mn); 4. lowercase (per character);
5. split on whitespace, and isolate each punctuation character (ASCII punctuation, which
   includes the ASCII symbols ``$+<=>^`|~``, and every Unicode ``P*`` character);
6. WordPiece: greedy longest-match-first with ``##`` continuations; a word longer than 100
   characters, or one with a piece not in the vocabulary, becomes ``[UNK]``;
7. ``[CLS]`` + pieces + ``[SEP]``, truncated to ``max_length`` (a warning says so).

As in the HF tokenizer, the special-token strings ``[PAD] [UNK] [CLS] [SEP] [MASK]`` written
literally (case-sensitive) in a text are matched first, on the raw text, and map to their ids.

Prompt rules (:class:`TextEncoder`)
-----------------------------------
* A prompt must be ``str`` or UTF-8 ``bytes``; anything else, or bytes that are not valid
  UTF-8, raises :class:`~anyact_runtime.errors.AnyActError`.
* An empty or whitespace-only prompt is **rejected** by :meth:`TextEncoder.encode`: "no text" is
  not a prompt. The unconditional path is explicit: :meth:`TextEncoder.unconditional`.
* :meth:`TextEncoder.unconditional` is the zero vector of size 384. The generator is trained
  with the text vector replaced by this same zero vector for condition dropout (its ``drop``
  flag multiplies the text vector by 0), so classifier-free guidance uses exactly the vector
  the model learnt as "no condition" — never an accident of encoding an empty string.
* A prompt longer than ``max_length`` tokens (128 including ``[CLS]``/``[SEP]``) is truncated
  with a :class:`UserWarning`.
"""
from __future__ import annotations

import re
import unicodedata
import warnings
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np

from ..cards import TextEncoderCard
from ..errors import AnyActError
from ..resources import model_path
from ..sessions import session

__all__ = [
    "TEXT_DIM", "MAX_LENGTH", "DEFAULT_MODEL_DIR", "default_model_dir",  # noqa: F822 (module __getattr__)
    "TextError", "WordPieceTokenizer", "TextEncoder", "check_prompt",
]

TEXT_DIM = 384
MAX_LENGTH = 128
MAX_CHARS_PER_WORD = 100
GRAPH_NAME = "text_encoder.onnx"
VOCAB_NAME = "vocab.txt"
CARD_NAME = "text_encoder.json"


def default_model_dir() -> Path:
    """The shipped text encoder: ``text_encoder/`` in :func:`~anyact_runtime.resources.models_dir`."""
    return model_path("text_encoder")


def __getattr__(name: str):
    # DEFAULT_MODEL_DIR is resolved when first read, not at import (the resolver may raise)
    if name == "DEFAULT_MODEL_DIR":
        return default_model_dir()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


class TextError(AnyActError):
    """A prompt that cannot be encoded (wrong type, not UTF-8, empty)."""


# --------------------------------------------------------------------------------------------
# character classes (those of the HF `tokenizers` BERT normalizer / pre-tokenizer)

# Rust `char::is_whitespace` (the Unicode White_Space property), plus tab/newline/CR.
_WHITESPACE = frozenset(
    "\t\n\x0b\x0c\r \x85\xa0\u1680" + "".join(map(chr, range(0x2000, 0x200B)))
    + "\u2028\u2029\u202f\u205f\u3000")
_ASCII_PUNCT = frozenset('!"#$%&\'()*+,-./:;<=>?@[\\]^_`{|}~')


# The HF tokenizer takes Unicode categories from the `unicode_categories` crate, whose tables
# predate the characters below (added in Unicode 10-14, mostly marks and punctuation of rare
# scripts): it treats them as ordinary letters, so we do too (found by tokenising every code
# point with `tokenizers` 0.23 under Python's Unicode 14.0 tables). Three were re-categorised
# since: U+166D (now So, punctuation there), U+1734 (now Mc, Mn there), U+111C9 (now Mn, Po there).
_HF_UNKNOWN_RANGES = """
61D 7FD 890-891 898-89F 8CA-8E2 9FD-9FE A76 AFA-AFF B55 C04 C3C C77 C84 D00 D3B-D3C D81
EBA 180F 1885-1886 1ABF-1ACE 1B7D-1B7E 1DF6-1DFB 2E43-2E4F 2E52-2E5D A82C A8C5 A8FF A9BD
10D24-10D27 10EAB-10EAD 10F46-10F50 10F55-10F59 10F82-10F89 11070 11073-11074 110C2 110CD
111CF 1123E 1133B 11438-1143F 11442-11444 11446 1144B-1144F 1145A-1145B 1145D-1145E
11660-1166C 116B9 1182F-11837 11839-1183B 1193B-1193C 1193E 11943-11946 119D4-119D7
119DA-119DB 119E0 119E2 11A01-11A0A 11A33-11A38 11A3B-11A47 11A51-11A56 11A59-11A5B
11A8A-11A96 11A98-11A9C 11A9E-11AA2 11C30-11C36 11C38-11C3D 11C3F 11C41-11C45 11C70-11C71
11C92-11CA7 11CAA-11CB0 11CB2-11CB3 11CB5-11CB6 11D31-11D36 11D3A 11D3C-11D3D 11D3F-11D45
11D47 11D90-11D91 11D95 11D97 11EF3-11EF4 11EF7-11EF8 11FFF 12FF1-12FF2 13430-13438
16E97-16E9A 16F4F 16FE2 16FE4 1CF00-1CF2D 1CF30-1CF46 1E000-1E006 1E008-1E018 1E01B-1E021
1E023-1E024 1E026-1E02A 1E130-1E136 1E2AE 1E2EC-1E2EF 1E944-1E94A 1E95E-1E95F
"""


def _parse_ranges(spec: str) -> frozenset[str]:
    out = set()
    for item in spec.split():
        lo, _, hi = item.partition("-")
        out.update(map(chr, range(int(lo, 16), int(hi or lo, 16) + 1)))
    return frozenset(out)


_HF_UNKNOWN = _parse_ranges(_HF_UNKNOWN_RANGES)
_CATEGORY_OVERRIDE = {"\u166d": "Po", "\u1734": "Mn", "\U000111c9": "Po"}


def _category(ch: str) -> str:
    """The Unicode category as the HF tokenizer sees it ("Lo" for characters it does not know)."""
    if ch in _HF_UNKNOWN:
        return "Lo"
    return _CATEGORY_OVERRIDE.get(ch) or unicodedata.category(ch)


def _is_whitespace(ch: str) -> bool:
    return ch in _WHITESPACE


def _is_control(ch: str) -> bool:
    if ch in "\t\n\r":
        return False
    return _category(ch) in ("Cc", "Cf", "Cs", "Co")   # not Cn: unassigned code points stay


def _is_punctuation(ch: str) -> bool:
    return ch in _ASCII_PUNCT or _category(ch)[0] == "P"


def _is_cjk(cp: int) -> bool:
    return (0x4E00 <= cp <= 0x9FFF or 0x3400 <= cp <= 0x4DBF or 0x20000 <= cp <= 0x2A6DF
            or 0x2A700 <= cp <= 0x2B73F or 0x2B740 <= cp <= 0x2B81F or 0x2B920 <= cp <= 0x2CEAF
            or 0xF900 <= cp <= 0xFAFF or 0x2F800 <= cp <= 0x2FA1F)


def normalize(text: str) -> str:
    """Steps 1-4 of the module docstring (clean, CJK spacing, strip accents, lowercase)."""
    out = []
    for ch in text:
        if ch == "\x00" or ch == "\ufffd" or _is_control(ch):
            continue
        if _is_whitespace(ch):
            out.append(" ")
        elif _is_cjk(ord(ch)):
            out.append(f" {ch} ")
        else:
            out.append(ch)
    text = unicodedata.normalize("NFD", "".join(out))
    # lowercase per character (as the HF normalizer does: no context-dependent final sigma)
    return "".join(ch.lower() for ch in text if _category(ch) != "Mn")


def pre_tokenize(text: str) -> list[str]:
    """Step 5: whitespace split, then every punctuation character is its own word."""
    words: list[str] = []
    for chunk in text.split(" "):
        cur: list[str] = []
        for ch in chunk:
            if _is_whitespace(ch):        # cannot survive normalize(); kept for direct callers
                if cur:
                    words.append("".join(cur))
                    cur = []
            elif _is_punctuation(ch):
                if cur:
                    words.append("".join(cur))
                    cur = []
                words.append(ch)
            else:
                cur.append(ch)
        if cur:
            words.append("".join(cur))
    return words


# --------------------------------------------------------------------------------------------

class WordPieceTokenizer:
    """BERT-uncased WordPiece tokenizer (pure Python) for the MiniLM vocabulary.

    ``encode(text) -> (input_ids, attention_mask)``, both int64 ``(L,)`` with ``L <= max_length``;
    ``encode_batch(texts) -> (input_ids, attention_mask)``, int64 ``(B, L_max)``, padded with
    ``[PAD]`` (id 0) and mask 0.
    """

    def __init__(self, vocab_path: str | Path, max_length: int = MAX_LENGTH):
        vocab_path = Path(vocab_path)
        if not vocab_path.is_file():
            raise AnyActError(f"vocabulary not found: {vocab_path}")
        if int(max_length) < 2:
            raise AnyActError(f"max_length must be >= 2 (room for [CLS] and [SEP]), got {max_length}")
        self.max_length = int(max_length)
        tokens = vocab_path.read_text(encoding="utf-8").split("\n")
        if tokens and tokens[-1] == "":
            tokens.pop()
        self.vocab: dict[str, int] = {}
        for i, t in enumerate(tokens):
            t = t.rstrip("\r")
            self.vocab.setdefault(t, i)
        self.inv_vocab = {i: t for t, i in self.vocab.items()}
        try:
            self.pad_id = self.vocab["[PAD]"]
            self.unk_id = self.vocab["[UNK]"]
            self.cls_id = self.vocab["[CLS]"]
            self.sep_id = self.vocab["[SEP]"]
        except KeyError as e:
            raise AnyActError(f"vocabulary {vocab_path} lacks the special token {e}") from None
        self._cache: dict[str, list[int]] = {}
        specials = [t for t in ("[PAD]", "[UNK]", "[CLS]", "[SEP]", "[MASK]") if t in self.vocab]
        self._special_re = re.compile("(" + "|".join(map(re.escape, sorted(specials, key=len, reverse=True))) + ")")

    def __len__(self) -> int:
        return len(self.vocab)

    # -- pieces ---------------------------------------------------------------------------
    def _wordpiece(self, word: str) -> list[int]:
        hit = self._cache.get(word)
        if hit is not None:
            return hit
        if len(word) > MAX_CHARS_PER_WORD:
            ids = [self.unk_id]
        else:
            ids = []
            start, n = 0, len(word)
            while start < n:
                end = n
                cur = None
                while start < end:
                    sub = word[start:end]
                    if start > 0:
                        sub = "##" + sub
                    cur = self.vocab.get(sub)
                    if cur is not None:
                        break
                    end -= 1
                if cur is None:
                    ids = [self.unk_id]
                    break
                ids.append(cur)
                start = end
        if len(self._cache) < 65536:
            self._cache[word] = ids
        return ids

    def tokenize_ids(self, text: str) -> list[int]:
        """Word-piece ids of ``text`` without special tokens and without truncation."""
        ids: list[int] = []
        for k, part in enumerate(self._special_re.split(text)):
            if k % 2:                      # a literal special token
                ids.append(self.vocab[part])
                continue
            for word in pre_tokenize(normalize(part)):
                ids.extend(self._wordpiece(word))
        return ids

    def tokenize(self, text: str) -> list[str]:
        return [self.inv_vocab[i] for i in self.tokenize_ids(text)]

    # -- encoding -------------------------------------------------------------------------
    def encode(self, text: str) -> tuple[np.ndarray, np.ndarray]:
        if not isinstance(text, str):
            raise TextError(f"text must be str, got {type(text).__name__}")
        pieces = self.tokenize_ids(text)
        room = self.max_length - 2
        if len(pieces) > room:
            shown = text if len(text) <= 40 else text[:37] + "..."
            warnings.warn(
                f"prompt {shown!r} has {len(pieces) + 2} tokens and was truncated to "
                f"max_length={self.max_length} tokens", UserWarning, stacklevel=2)
            pieces = pieces[:room]
        ids = np.asarray([self.cls_id, *pieces, self.sep_id], dtype=np.int64)
        return ids, np.ones_like(ids)

    def encode_batch(self, texts: Sequence[str]) -> tuple[np.ndarray, np.ndarray]:
        rows = [self.encode(t) for t in texts]
        if not rows:
            raise TextError("encode_batch needs at least one text")
        n = max(len(r[0]) for r in rows)
        ids = np.full((len(rows), n), self.pad_id, dtype=np.int64)
        mask = np.zeros((len(rows), n), dtype=np.int64)
        for b, (i, m) in enumerate(rows):
            ids[b, :len(i)] = i
            mask[b, :len(m)] = m
        return ids, mask

    def decode(self, ids: Iterable[int]) -> list[str]:
        return [self.inv_vocab.get(int(i), "[UNK]") for i in ids]


# --------------------------------------------------------------------------------------------

def check_prompt(prompt: object) -> str:
    """The prompt as ``str``; raises :class:`TextError` for the cases in the module docstring."""
    if isinstance(prompt, (bytes, bytearray, memoryview)):
        try:
            prompt = bytes(prompt).decode("utf-8")
        except UnicodeDecodeError as e:
            raise TextError(f"prompt is not valid UTF-8 ({e.reason} at byte {e.start}); "
                            "pass str or UTF-8 encoded bytes") from None
    elif not isinstance(prompt, str):
        raise TextError(f"prompt must be str or UTF-8 bytes, got {type(prompt).__name__}")
    if not prompt.strip() or not normalize(prompt).strip():
        raise TextError(
            f"prompt {prompt!r} is empty or whitespace-only; for the unconditional embedding "
            "(classifier-free guidance) use TextEncoder.unconditional() explicitly")
    return prompt


class TextEncoder:
    """The frozen MiniLM-L6 sentence encoder: prompts -> unit-norm float32 ``(B, 384)``.

    ``model_dir`` (default :func:`default_model_dir`, i.e. ``$ANYACT_MODELS/text_encoder`` or
    the installed ``anyact_runtime.models/text_encoder``) holds ``text_encoder.onnx``, ``vocab.txt`` and the model card
    ``text_encoder.json`` (which gives ``max_length``).
    """

    dim = TEXT_DIM

    def __init__(self, model_dir: str | Path | None = None, max_length: int | None = None):
        self.model_dir = Path(model_dir) if model_dir is not None else default_model_dir()
        graph = self.model_dir / GRAPH_NAME
        vocab = self.model_dir / VOCAB_NAME
        for p in (graph, vocab):
            if not p.is_file():
                raise AnyActError(f"text encoder file missing: {p} "
                                  "(run `python -m anyact_export.text_encoder --out models/text_encoder`)")
        card = self.model_dir / CARD_NAME
        self.card = TextEncoderCard.load(card) if card.is_file() else TextEncoderCard.from_dict({})
        if max_length is None:
            max_length = MAX_LENGTH if self.card.max_length is None else self.card.max_length
        self.tokenizer = WordPieceTokenizer(vocab, max_length=max_length)
        self.session = session(graph)
        self._inputs = {i.name for i in self.session.get_inputs()}
        self._output = self.session.get_outputs()[0].name

    @property
    def max_length(self) -> int:
        return self.tokenizer.max_length

    def encode(self, texts: Sequence[str | bytes] | str | bytes) -> np.ndarray:
        """Unit-norm float32 ``(B, 384)`` for a list of prompts (a single prompt gives ``(1, 384)``)."""
        if isinstance(texts, (str, bytes, bytearray)):
            texts = [texts]
        if not isinstance(texts, (list, tuple)):
            raise TextError(f"texts must be a list of prompts, got {type(texts).__name__}")
        if not texts:
            raise TextError("texts is empty: give at least one prompt")
        prompts = [check_prompt(t) for t in texts]
        out = np.empty((len(prompts), TEXT_DIM), dtype=np.float32)
        # one run per prompt, unpadded: a prompt's vector never depends on the other prompts of
        # the call (and quantised graphs with per-call activation scales stay batch-invariant)
        for b, p in enumerate(prompts):
            ids, mask = self.tokenizer.encode(p)
            feeds = {"input_ids": ids[None], "attention_mask": mask[None]}
            out[b] = self.session.run([self._output], {k: v for k, v in feeds.items() if k in self._inputs})[0][0]
        return out

    def unconditional(self, batch: int | None = None) -> np.ndarray:
        """The explicit unconditional embedding: zeros ``(384,)`` (or ``(batch, 384)``).

        The generator's condition dropout replaces the text vector by this same zero vector, so
        this is the "no text" input of classifier-free guidance.
        """
        shape = (TEXT_DIM,) if batch is None else (int(batch), TEXT_DIM)
        return np.zeros(shape, dtype=np.float32)
