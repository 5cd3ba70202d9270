"""What the notebooks teach with: worked examples of the paper's equations, primers, and the exercises.

:mod:`.explain`            the paper's equations term by term beside the library's vectorised functions, and what
                           the context regions are, said from the configuration the runs read
:mod:`.primers`            the model's anatomy, one sentence scored by hand, one scene decoded three ways
:mod:`.geometry_drift`     how far training moved the box attention's geometric weights ω_G (notebook 05)
:mod:`.exercises`          the notebooks' exercises: an open cell, its check, and when solutions are shown
:mod:`.exercise_solutions` the teacher's solutions, one function each, kept apart
"""
