"""The paper's experiments: ``spacearm reproduce`` (:mod:`.reproduce`), the parameter study
(:mod:`.study`) and the figures (:mod:`.figures`)."""
