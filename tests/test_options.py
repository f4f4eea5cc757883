"""Options objects check every field at construction (fitting.Options, TrackOptions,
DetectOptions): one InputError naming the field and what it accepts, unknown keywords too."""

import dataclasses
import math

import numpy as np
import pytest

import fitting
import tracking
from stabfit_common import InputError

NAN, INF = math.nan, math.inf


@pytest.mark.parametrize(
    ("make", "error", "message"),
    [
        # fitting.Options
        (lambda: fitting.Options(max_iterations=0), fitting.InputError,
         "Options: max_iterations=0; expected a whole number >= 1"),
        (lambda: fitting.Options(max_iterations=2.5), fitting.InputError,
         "Options: max_iterations=2.5; expected a whole number >= 1"),
        (lambda: fitting.Options(max_iterations=True), fitting.InputError,
         "Options: max_iterations=True; expected a whole number >= 1"),
        (lambda: fitting.Options(tolerance=0.0), fitting.InputError,
         "Options: tolerance=0.0; expected a positive number"),
        (lambda: fitting.Options(tolerance=NAN), fitting.InputError,
         "Options: tolerance=nan; expected a positive number"),
        (lambda: fitting.Options(tolerance="1e-6"), fitting.InputError,
         "Options: tolerance='1e-6'; expected a positive number"),
        (lambda: fitting.Options(noise="exact"), fitting.InputError,
         "Options: noise='exact'; expected one of 'auto', 'estimate', 'sigma'"),
        (lambda: fitting.Options(coloured="yes"), fitting.InputError,
         "Options: coloured='yes'; expected True or False"),
        (lambda: fitting.Options(hmax=-1e-3), fitting.InputError,
         "Options: hmax=-0.001; expected a positive number or None"),
        (lambda: fitting.Options(hmax=INF), fitting.InputError,
         "Options: hmax=inf; expected a positive number or None"),
        (lambda: fitting.Options(warm_start_new="ones"), fitting.InputError,
         "Options: warm_start_new='ones'; expected one of 'zero', 'equation_error' or a "
         "mapping of parameter names to finite numbers"),
        (lambda: fitting.Options(warm_start_new={"Cma0": NAN}), fitting.InputError,
         "Options: warm_start_new={'Cma0': nan}; expected one of"),
        (lambda: fitting.Options(progress="bar"), fitting.InputError,
         "Options: progress='bar'; expected a callable or None"),
        (lambda: fitting.Options(max_iteration=10), fitting.InputError,
         "Options: unknown setting 'max_iteration'; the settings are max_iterations, "
         "tolerance, noise, coloured, hmax, warm_start_new, progress"),
        # tracking.DetectOptions
        (lambda: tracking.DetectOptions(noise_floor=0.0), tracking.InputError,
         "DetectOptions: noise_floor=0.0; expected a positive number"),
        (lambda: tracking.DetectOptions(min_snr=-1.0), tracking.InputError,
         "DetectOptions: min_snr=-1.0; expected a finite number >= 0"),
        (lambda: tracking.DetectOptions(max_shift=INF), tracking.InputError,
         "DetectOptions: max_shift=inf; expected a positive number"),
        (lambda: tracking.DetectOptions(huber=None), tracking.InputError,
         "DetectOptions: huber=None; expected a positive number"),
        (lambda: tracking.DetectOptions(tukey=-4.685), tracking.InputError,
         "DetectOptions: tukey=-4.685; expected a positive number"),
        (lambda: tracking.DetectOptions(outlier=0), tracking.InputError,
         "DetectOptions: outlier=0; expected a positive number (inf allowed)"),
        (lambda: tracking.DetectOptions(max_iter=0), tracking.InputError,
         "DetectOptions: max_iter=0; expected a whole number >= 1"),
        (lambda: tracking.DetectOptions(snr=8), tracking.InputError,
         "DetectOptions: unknown setting 'snr'; the settings are noise_floor, min_snr, "
         "max_shift, huber, tukey, outlier, max_iter"),
        (lambda: tracking.DetectOptions(*range(1, 9)), tracking.InputError,
         "DetectOptions: 8 settings given by position, it has 7"),
        (lambda: tracking.DetectOptions(0.1, noise_floor=0.2), tracking.InputError,
         "DetectOptions: noise_floor given twice (by position and by name)"),
        # tracking.TrackOptions
        (lambda: tracking.TrackOptions(detect={"min_snr": 5}), tracking.InputError,
         "TrackOptions: detect={'min_snr': 5}; expected a DetectOptions"),
        (lambda: tracking.TrackOptions(min_marks=1), tracking.InputError,
         "TrackOptions: min_marks=1; expected a whole number >= 2"),
        (lambda: tracking.TrackOptions(reject=-5.0), tracking.InputError,
         "TrackOptions: reject=-5.0; expected a positive number (inf allowed)"),
        (lambda: tracking.TrackOptions(fiducial_gate=NAN), tracking.InputError,
         "TrackOptions: fiducial_gate=nan; expected a positive number"),
        (lambda: tracking.TrackOptions(mark_gate="9"), tracking.InputError,
         "TrackOptions: mark_gate='9'; expected a positive number"),
        (lambda: tracking.TrackOptions(max_coast=-1), tracking.InputError,
         "TrackOptions: max_coast=-1; expected a whole number >= 0"),
        (lambda: tracking.TrackOptions(flag_repeats="no"), tracking.InputError,
         "TrackOptions: flag_repeats='no'; expected True or False"),
        (lambda: tracking.TrackOptions(min_snr=5), tracking.InputError,
         "TrackOptions: unknown setting 'min_snr'; the settings are detect, min_marks, "
         "reject, fiducial_gate, mark_gate, max_coast, flag_repeats"),
        # replace() goes through the same checks
        (lambda: dataclasses.replace(tracking.TrackOptions(), max_coast=2.0), tracking.InputError,
         "TrackOptions: max_coast=2.0; expected a whole number >= 0"),
        (lambda: dataclasses.replace(fitting.Options(), bogus=1), fitting.InputError,
         "Options: unknown setting 'bogus'"),
    ],
)  # fmt: skip
def test_bad_options_are_one_line_naming_the_field(make, error, message):
    with pytest.raises(error) as caught:
        make()
    text = str(caught.value)
    assert text.startswith(message) and "\n" not in text
    assert isinstance(caught.value, InputError)  # the common base catches every package's


def test_good_options_are_kept_as_given():
    # numpy scalars are numbers; inf is "never" where the docs allow it
    fit = fitting.Options(
        max_iterations=np.int64(5),
        tolerance=np.float64(1e-8),
        noise="sigma",
        coloured=np.bool_(False),
        hmax=1e-3,
        warm_start_new={"Cma0": -1.5, "Cmq0": np.float64(2.0)},
        progress=print,
    )
    assert fit.max_iterations == 5 and fit.noise == "sigma" and fit.warm_start_new["Cma0"] == -1.5
    detect = tracking.DetectOptions(0.01, min_snr=0.0, outlier=INF)
    track = tracking.TrackOptions(detect=detect, min_marks=2, reject=INF, max_coast=0)
    assert track.detect.noise_floor == 0.01 and track.detect.outlier == INF
    assert (track.min_marks, track.reject, track.max_coast) == (2, INF, 0)
    assert dataclasses.replace(track, flag_repeats=False).flag_repeats is False
    # the defaults pass their own checks
    assert fitting.Options() == fitting.Options(**dataclasses.asdict(fitting.Options()))
    assert tracking.TrackOptions().detect == tracking.DetectOptions()


def test_every_field_has_a_rule():
    from stabfit_common import checked_options, whole

    @dataclasses.dataclass(frozen=True)
    class Two:
        a: int = 1
        b: int = 2

    with pytest.raises(TypeError, match="Two: fields and rules differ: b"):
        checked_options(InputError, a=whole(0))(Two)
