"""PaliGemma tokenizer formats on a tiny SentencePiece model trained at test time."""

import io

import numpy as np
import pytest

from pointmap_jax.models.tokenizer import PaligemmaTokenizer, WordHashTokenizer, discretize_state


@pytest.fixture(scope="module")
def sp_model(tmp_path_factory):
    import sentencepiece as spm

    corpus = [
        "pick the red cup and place it in the sink",
        "open the left door of the cabinet",
        "Task: close the drawer, State: 12 128 255;",
        "Action: turn on the stove burner",
        "0 1 2 3 4 5 6 7 8 9 10 100 127 200 255",
        "press the button on the coffee machine",
    ] * 20
    path = tmp_path_factory.mktemp("sp") / "tiny.model"
    model = io.BytesIO()
    spm.SentencePieceTrainer.train(
        sentence_iterator=iter(corpus),
        model_writer=model,
        vocab_size=120,
        model_type="bpe",
        bos_id=2,
        eos_id=1,
        pad_id=0,
        unk_id=3,
        user_defined_symbols=["\n"],
        hard_vocab_limit=False,
    )
    path.write_bytes(model.getvalue())
    return path


def test_discretize_state_is_256_uniform_bins():
    state = np.array([-1.0, -0.99, 0.0, 0.5, 0.999, 1.0, -1.5])
    # independent closed form: floor((s + 1) / 2 * 256), clipped to 255 at the top; below -1 -> -1
    expect = np.where(state < -1, -1, np.minimum(np.floor((state + 1) / 2 * 256), 255)).astype(int)
    np.testing.assert_array_equal(discretize_state(state), expect)


def test_pi0_format(sp_model):
    tok = PaligemmaTokenizer(sp_model, max_len=24)
    tokens, mask = tok.tokenize("  open_the left door\n")
    n = int(mask.sum())
    assert tokens[0] == 2  # BOS
    assert tokens.dtype == np.int32 and mask.dtype == bool and tokens.shape == (24,)
    assert mask[:n].all() and not mask[n:].any() and (tokens[n:] == 0).all()
    newline = tok._sp.encode("\n")  # the separately encoded "start of answer" token(s)
    assert list(tokens[n - len(newline) : n]) == newline and tok.decode(newline).strip(" ") == "\n"
    assert tok.decode(tokens[1 : n - len(newline)]) == "open the left door"


def test_pi05_format_with_state(sp_model):
    tok = PaligemmaTokenizer(sp_model, max_len=64)
    state = np.array([-1.0, 0.0, 0.999])
    text = tok.prompt_text("close_the drawer", state)
    assert text == "Task: close the drawer, State: 0 128 255;\nAction: "
    tokens, mask = tok.tokenize("close_the drawer", state)
    assert tokens[0] == 2 and tok.decode(tokens[1 : int(mask.sum())]).strip() == text.strip()


def test_truncation_warns(sp_model, caplog):
    tok = PaligemmaTokenizer(sp_model, max_len=5)
    tokens, mask = tok.tokenize("pick the red cup and place it in the sink")
    assert tokens.shape == (5,) and mask.all()
    assert "truncated" in caplog.text


def test_missing_model_file_is_explained(tmp_path):
    with pytest.raises(FileNotFoundError, match=r"paligemma_tokenizer\.model"):
        PaligemmaTokenizer(tmp_path / "nope.model")


def test_word_hash_tokenizer_puts_the_pi05_state_first():
    """The stand-in tokenizer gives pi0.5 its state: one reserved id (3 + bin) per dimension right after BOS, the
    bins of `discretize_state` clipped to the outer ones, then the words above the reserved range; a prompt too
    long for max_len loses words, never the state."""
    words = WordHashTokenizer(12, vocab_size=1024)
    state = np.array([-1.5, -1.0, 0.0, 0.999, 2.0])
    ids, mask = words.tokenize("close the drawer", state)
    expected_bins = np.clip(discretize_state(state), 0, 255)
    assert ids[0] == 2 and list(ids[1:6]) == list(3 + expected_bins) and list(expected_bins) == [0, 0, 128, 255, 255]
    assert mask.sum() == 9 and all(259 <= i < 1024 for i in ids[6:9])
    assert list(ids[6:9]) == list(words.tokenize("Close the drawer", state)[0][6:9])  # words are case-insensitive
    long, long_mask = words.tokenize("pick the mug from the counter and place it under the machine", state)
    assert long_mask.all() and list(long[:6]) == list(ids[:6])
    plain, _ = WordHashTokenizer(12, vocab_size=1024).tokenize("close the drawer")
    assert all(3 <= i < 1024 for i in plain[1:4])  # without a state, words use every id above BOS
    with pytest.raises(ValueError, match="vocab_size > 259"):
        WordHashTokenizer(12, vocab_size=64).tokenize("close the drawer", state)
