"""The paper's five experimental conditions (methods.md Sec. 5.3), one definition for every service,
the wire schema, the configuration and the study.

nP, Tk, In: the DD model schedules k⊥ with the preset's reward slopes; Ha: an expert human partner
shares the handle; Na: no assistance.
"""

CONDITIONS: tuple[str, ...] = ("nP", "Tk", "In", "Ha", "Na")
DD_CONDITIONS: tuple[str, ...] = ("nP", "Tk", "In")  # the conditions whose k⊥ the DD model schedules
