"""The bench's timing helpers (ctr_fmu.validation.bench): what they call and in which order; the
figures themselves are measured by ``python -m ctr_fmu.bench``, never asserted here."""

from ctr_fmu.validation.bench import alternated_times


def test_alternated_times_interleaves_the_two_calls():
    order = []
    t_fn, t_ref, ratio = alternated_times(lambda: order.append("f"), lambda: order.append("r"), calls=5, rounds=3)
    assert order == ["f", "r"] * (1 + 5 * 3)  # one warm-up pair, then strictly alternating
    assert t_fn > 0.0 and t_ref > 0.0 and ratio > 0.0
