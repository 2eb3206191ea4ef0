//! `codegen eval`'s row loop: the model's symbols read by name through `rowcsv`, the law
//! evaluated by the interpreter into one reused buffer (only the nodes the outputs need: 116 of
//! the paper model's 184), the outputs written in shortest round-trip form. A module of the binary, not of the library (whose files others own); the
//! root package's bench includes this file by path to time it.

use codegen::{Derived, Id};
use std::io::{Read, Write};

/// Why an evaluation stopped.
#[derive(Debug)]
pub enum EvalError {
    /// The input (header, a row, a cell): the message names the row and column.
    Read(rowcsv::ReadError),
    /// Writing the output.
    Write(std::io::Error),
}

/// An input whose header has been read and matched to the law's symbols.
pub struct EvalCsv<'d, R: Read> {
    d: &'d Derived,
    rd: rowcsv::RowReader<R>,
    /// Symbol index of each column read (the model's input symbol is solved for, not read).
    slots: Vec<usize>,
    outputs: Vec<(String, Id)>,
}

impl<'d, R: Read> EvalCsv<'d, R> {
    /// Reads the header of `input`: every symbol of the law but the input is a required column.
    pub fn new(d: &'d Derived, input: R) -> Result<Self, rowcsv::ReadError> {
        let symbols = d.arena.symbols();
        let slots: Vec<usize> = (0..symbols.len()).filter(|&k| symbols[k] != d.model.input.name).collect();
        let names: Vec<&str> = slots.iter().map(|&k| symbols[k].as_str()).collect();
        let rd = rowcsv::RowReader::new(input, &names)?;
        Ok(EvalCsv { d, rd, slots, outputs: codegen::law_outputs(&d.law) })
    }

    /// Writes the header (`alpha1.., e1.., d, u`) and one row per input row (parsed on a second
    /// thread); returns the rows.
    pub fn run(self, output: impl Write) -> Result<usize, EvalError>
    where
        R: Send,
    {
        let mut out = rowcsv::RowWriter::new(output);
        let names: Vec<&str> = self.outputs.iter().map(|o| o.0.as_str()).collect();
        out.header(&names).map_err(EvalError::Write)?;
        let roots: Vec<Id> = self.outputs.iter().map(|o| o.1).collect();
        let order = self.d.arena.reachable(&roots);
        let mut vals = vec![0.0; self.d.arena.symbols().len()];
        let mut nodes = vec![0.0; self.d.arena.len()];
        let mut line = vec![0.0; self.outputs.len()];
        let (d, slots, outputs) = (self.d, &self.slots, &self.outputs);
        let rows = self
            .rd
            .each_row(|cells| {
                for (&k, &c) in slots.iter().zip(cells) {
                    vals[k] = c;
                }
                d.arena.eval_into(&order, &vals, &mut nodes);
                for (l, o) in line.iter_mut().zip(outputs) {
                    *l = nodes[o.1.index()];
                }
                out.row(&line, &[])
            })
            .map_err(|e| match e {
                rowcsv::Stop::Read(e) => EvalError::Read(e),
                rowcsv::Stop::Caller(e) => EvalError::Write(e),
            })?;
        out.finish().map_err(EvalError::Write)?;
        Ok(rows)
    }
}
