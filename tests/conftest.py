"""The suite's shared set-up: one JAX compilation cache for the whole run.

Most of the suite's time is XLA compiling the trainer's programs, and many tests
compile the same ones: both pytest-xdist workers, and every ``fqjax`` command a test
starts in a subprocess. So the run shares JAX's persistent compilation cache: the
first process to compile a program writes it to a folder, the others load it (the
same executable, so the same bits). Only the default suite (``-m 'not slow'``) does
this; its one test that SIGKILLs a process starts it without the cache. The folder is
made fresh for each run and
removed at its end, so a run never sees another run's programs; set
``JAX_COMPILATION_CACHE_DIR`` yourself to keep one between runs (it is then left
alone). The variables are set in the controlling process before JAX starts, and
xdist's workers and the tests' subprocesses inherit them.
"""
import os
import shutil
import tempfile

#: Programs that compile faster than this are not written (JAX's default is 1 s,
#: which leaves out the many 0.1-1 s programs of small tests).
MIN_COMPILE_SECS = "0.2"


def pytest_configure(config):
    if hasattr(config, "workerinput"):      # an xdist worker: the controller set it up
        return
    if "not slow" not in (config.option.markexpr or ""):
        # The slow tier SIGKILLs processes at random moments, and JAX writes a cache
        # entry in place: a kill could leave half of one for the next process to load.
        return
    if "JAX_COMPILATION_CACHE_DIR" not in os.environ:
        folder = tempfile.mkdtemp(prefix="fqjax-tests-xla-")
        config.fqjax_cache_folder = folder
        os.environ["JAX_COMPILATION_CACHE_DIR"] = folder
    os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", MIN_COMPILE_SECS)
    # A loaded program logs a C++ warning ("Assume version compatibility") per load.
    os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "2")


def pytest_unconfigure(config):
    folder = getattr(config, "fqjax_cache_folder", None)
    if folder:
        shutil.rmtree(folder, ignore_errors=True)
