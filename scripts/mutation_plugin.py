"""pytest plugin for ``scripts/mutation_test.sh`` only: lets mutmut's mutants reach the add-on
as Blender runs it.

The Blender tests run the *installed* extension, whose modules are named
``bl_ext.user_default.refit.refit_addon...``; mutmut names its mutants after the source's
``refit_addon...`` and activates a mutant only in a module of that name. This plugin maps
the installed names back to the source's, for the trampolines and for mutmut's record of
which test calls which function.
"""

from __future__ import annotations

import mutmut.mutation.trampoline as trampoline

INSTALLED = "bl_ext.user_default.refit."


def _source_name(name: str) -> str:
    return name[len(INSTALLED):] if name.startswith(INSTALLED) else name


_wrap = trampoline.wrap_in_trampoline
_record = trampoline.record_trampoline_hit


def wrap_in_trampoline(mutants_dict, is_classmethod=False):
    decorate = _wrap(mutants_dict, is_classmethod)

    def mutated(func):
        func.__module__ = _source_name(func.__module__)
        return decorate(func)

    return mutated


def record_trampoline_hit(name, caller=None):
    return _record(_source_name(name), caller=None if caller is None else _source_name(caller))


trampoline.wrap_in_trampoline = wrap_in_trampoline
trampoline.record_trampoline_hit = record_trampoline_hit
