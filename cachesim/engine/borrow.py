"""Structs held by reference whose fields a function compiled without reference counting may read.

The replay's job and episode are numba structs held by reference (:mod:`.refs`, :mod:`.loop`).
Reading a field of such a struct normally takes a reference on it, an atomic increment and a
decrement later, and the event loop reads fields at every step of every decision. A function
compiled with ``_nrt=False`` takes none: it borrows what it reads, which is safe because the
job outlives every call of the loop and such a function neither stores nor returns what it
reads. This module is not part of the compiled kernel (:mod:`.link` links the modules that are).
"""

from __future__ import annotations

from llvmlite import ir
from numba.core import cgutils, imputils
from numba.core.datamodel import default_manager, models
from numba.core.typing.templates import AttributeTemplate, infer_getattr

_MEMINFO = ir.LiteralStructType([cgutils.intp_t, cgutils.voidptr_t, cgutils.voidptr_t, cgutils.voidptr_t,
                                 cgutils.intp_t])
"""numba's ``NRT_MemInfo``: reference count, destructor, its argument, data pointer, size."""


def _payload(context, builder, typ, val):
    """The fields of a struct held by reference, read through its MemInfo's data pointer as
    ``NRT_MemInfo_data_fast`` does, without requiring the runtime."""
    meminfo = cgutils.create_struct_proxy(typ)(context, builder, value=val).meminfo
    mi = builder.bitcast(meminfo, _MEMINFO.as_pointer())
    data = builder.load(cgutils.gep(builder, mi, 0, 3))
    valtype = typ.get_data_type()
    data = builder.bitcast(data, context.data_model_manager[valtype].get_value_type().as_pointer())
    return cgutils.create_struct_proxy(valtype)(context, builder, ref=data)


def register_borrowing(cls):
    """``structref.register``, except that a function compiled without reference counting
    (``_nrt=False``) may read the fields: it borrows them, which is safe because the struct
    outlives the call and such a function neither stores nor returns them. Elsewhere a field
    read takes a reference, as ``structref`` does. Fields are set only where reference counting
    is on."""
    default_manager.register(cls, models.StructRefModel)

    @infer_getattr
    class _Attrs(AttributeTemplate):
        key = cls

        def generic_resolve(self, typ, attr):
            return typ.field_dict.get(attr)

    @imputils.lower_getattr_generic(cls)
    def _get(context, builder, typ, val, attr):
        ret = getattr(_payload(context, builder, typ, val), attr)
        if not context.enable_nrt:
            return ret
        return imputils.impl_ret_borrowed(context, builder, typ.field_dict[attr], ret)

    @imputils.lower_setattr_generic(cls)
    def _set(context, builder, sig, args, attr):
        inst_type, val_type = sig.args
        instance, val = args
        dataval = _payload(context, builder, inst_type, instance)
        casted = context.cast(builder, val, val_type, inst_type.field_dict[attr])
        old = getattr(dataval, attr)
        context.nrt.incref(builder, val_type, casted)
        context.nrt.decref(builder, val_type, old)
        setattr(dataval, attr, casted)

    return cls
