//! `with_*` setters for the option types that may grow (`#[non_exhaustive]`): what a caller
//! outside the crate uses instead of a struct literal.
//!
//! Owns the macro only; each option type says what its fields mean.

/// Implements `$setter(self, value) -> Self` for each `$setter => $field: $ty` of `$ty`.
macro_rules! with_setters {
    ($ty:ident { $($setter:ident => $field:ident: $fty:ty),* $(,)? }) => {
        impl $ty {
            $(
                #[doc = concat!("These options with [`", stringify!($ty), "::", stringify!($field), "`] set to `value`.")]
                #[must_use]
                pub fn $setter(mut self, value: $fty) -> Self {
                    self.$field = value;
                    self
                }
            )*
        }
    };
}
