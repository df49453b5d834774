"""PaliGemma SentencePiece tokenizer with openpi's pi0 and pi0.5 prompt formats.

The PaliGemma model file (`paligemma_tokenizer.model`, 257,152 pieces) is not downloadable from here:
pass a local path. pi0 format: BOS + text + "\n" (the "start of answer" token). pi0.5 format (state given):
BOS + "Task: {text}, State: {s0 s1 ...};\nAction: " with each normalised state value discretised into 256
bins over [-1, 1]. Text is cleaned with strip(), "_" -> " ", "\n" -> " ". Padded with id 0 (mask False) to
`max_len`; longer prompts are truncated with a warning.
"""

import logging
import pathlib

import numpy as np

log = logging.getLogger(__name__)

STATE_BINS = 256


def discretize_state(state: np.ndarray) -> np.ndarray:
    """Normalised state [S] in [-1, 1] -> bin ids [S] (0..255; values below -1 give -1, as openpi does)."""
    return np.digitize(state, bins=np.linspace(-1, 1, STATE_BINS + 1)[:-1]) - 1


class PaligemmaTokenizer:
    def __init__(self, model_path: str | pathlib.Path, max_len: int = 48) -> None:
        import sentencepiece

        path = pathlib.Path(model_path).expanduser()
        if not path.is_file():
            raise FileNotFoundError(
                f"Tokenizer model {path} not found. Copy PaliGemma's `paligemma_tokenizer.model` there "
                "(it cannot be downloaded by this project)."
            )
        self._sp = sentencepiece.SentencePieceProcessor(model_file=str(path))
        self.max_len = max_len

    @property
    def vocab_size(self) -> int:
        return self._sp.vocab_size()

    def prompt_text(self, prompt: str, state: np.ndarray | None = None) -> str:
        """The exact text that is encoded (after BOS) for this prompt and optional pi0.5 state."""
        cleaned = prompt.strip().replace("_", " ").replace("\n", " ")
        if state is None:
            return cleaned
        state_str = " ".join(map(str, discretize_state(np.asarray(state))))
        return f"Task: {cleaned}, State: {state_str};\nAction: "

    def tokenize(self, prompt: str, state: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """-> (token ids [max_len] int32, mask [max_len] bool)."""
        text = self.prompt_text(prompt, state)
        tokens = self._sp.encode(text, add_bos=True)
        if state is None:
            tokens = tokens + self._sp.encode("\n")
        if len(tokens) > self.max_len:
            log.warning(
                "Prompt of %d tokens truncated to max_token_len=%d; raise max_token_len in the model config.",
                len(tokens),
                self.max_len,
            )
            tokens = tokens[: self.max_len]
        mask = [True] * len(tokens) + [False] * (self.max_len - len(tokens))
        tokens = tokens + [0] * (self.max_len - len(tokens))
        return np.asarray(tokens, np.int32), np.asarray(mask, bool)

    def decode(self, tokens: np.ndarray) -> str:
        return self._sp.decode([int(t) for t in tokens])


class WordHashTokenizer:
    """A stand-in for PaliGemma's tokenizer when its model file is not available (policies trained from scratch
    on the kitchen demos, their evaluation and serving): BOS (2) then one id per whitespace-separated word, a
    stable function of the word's characters. Not a language tokenizer; checkpoints trained with it record it
    in their assets and are served with it.

    With a state (pi0.5, which reads the robot state only through its prompt), the state's 256-bin ids come
    first as reserved ids 3..258 (one token per dimension, values clipped to the outer bins), then the words,
    hashed into [259, vocab): so a prompt too long for `max_len` loses words, never the state. Without a state,
    words hash into [3, vocab)."""

    STATE_OFFSET = 3

    def __init__(self, max_len: int, vocab_size: int = 64) -> None:
        if vocab_size < 4:
            raise ValueError(f"vocab_size must be >= 4, got {vocab_size}")
        self.max_len, self.vocab = max_len, vocab_size
        self._warned = False

    def _word(self, word: str, lowest: int) -> int:
        return lowest + sum(ord(c) * 31**k for k, c in enumerate(word)) % (self.vocab - lowest)

    def tokenize(self, prompt: str, state: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """-> (token ids [max_len] int32, mask [max_len] bool); `state` [S] is the normalised state (pi0.5)."""
        words = prompt.strip().lower().replace("_", " ").split()
        if state is None:
            ids = [2] + [self._word(w, self.STATE_OFFSET) for w in words]
        else:
            lowest = self.STATE_OFFSET + STATE_BINS
            if self.vocab <= lowest:
                raise ValueError(
                    f"WordHashTokenizer needs vocab_size > {lowest} to encode a state (pi0.5), got {self.vocab}; "
                    "raise the model's vocab_size."
                )
            bins = np.clip(discretize_state(np.asarray(state)), 0, STATE_BINS - 1)
            ids = [2] + [self.STATE_OFFSET + int(b) for b in bins] + [self._word(w, lowest) for w in words]
            if len(ids) > self.max_len and not self._warned:  # once: the dataset tokenizes every sample
                self._warned = True
                log.warning("Prompt of %d tokens (state and words) truncated to max_token_len=%d; raise it in the "
                            "model config to keep every word.", len(ids), self.max_len)  # fmt: skip
        ids = ids[: self.max_len]
        tokens = np.zeros(self.max_len, np.int32)
        tokens[: len(ids)] = ids
        return tokens, np.arange(self.max_len) < len(ids)
