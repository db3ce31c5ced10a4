//! System prognosis.
