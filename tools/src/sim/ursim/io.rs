//! The controller's IO as RTDE inputs set it (UR's RTDE guide, "Robot controller inputs"): the
//! digital outputs through their masks, the two standard analog outputs, the speed slider and
//! the external wrench.
//!
//! Every input field keeps its last written value. A data package takes effect once all of its
//! fields are written ([`Io::apply`]): a mask selects which outputs that package changes, so a
//! mask and its values sent together act together, whatever their order in the recipe.

use skind::rtde::types::Value;

/// One field of the guide's input table that is not a register.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum IoField {
    SpeedSliderMask,
    SpeedSliderFraction,
    DigitalOutputMask(DigitalGroup),
    DigitalOutput(DigitalGroup),
    StandardAnalogOutputMask,
    StandardAnalogOutputType,
    /// `standard_analog_output_0` / `_1`: a ratio of the output's range, [0, 1].
    StandardAnalogOutput(usize),
    ExternalForceTorque,
}

impl IoField {
    pub fn parse(name: &str) -> Option<IoField> {
        use DigitalGroup::*;
        Some(match name {
            "speed_slider_mask" => IoField::SpeedSliderMask,
            "speed_slider_fraction" => IoField::SpeedSliderFraction,
            "standard_digital_output_mask" => IoField::DigitalOutputMask(Standard),
            "standard_digital_output" => IoField::DigitalOutput(Standard),
            "configurable_digital_output_mask" => IoField::DigitalOutputMask(Configurable),
            "configurable_digital_output" => IoField::DigitalOutput(Configurable),
            "tool_digital_output_mask" => IoField::DigitalOutputMask(Tool),
            "tool_digital_output" => IoField::DigitalOutput(Tool),
            "standard_analog_output_mask" => IoField::StandardAnalogOutputMask,
            "standard_analog_output_type" => IoField::StandardAnalogOutputType,
            "standard_analog_output_0" => IoField::StandardAnalogOutput(0),
            "standard_analog_output_1" => IoField::StandardAnalogOutput(1),
            "external_force_torque" => IoField::ExternalForceTorque,
            _ => return None,
        })
    }
}

/// The digital outputs a mask addresses, and where they sit in `actual_digital_output_bits`
/// (the guide: bits 0-7 standard, 8-15 configurable, 16-17 tool).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DigitalGroup {
    Standard,
    Configurable,
    Tool,
}

impl DigitalGroup {
    const ALL: [DigitalGroup; 3] = [DigitalGroup::Standard, DigitalGroup::Configurable, DigitalGroup::Tool];

    const fn index(self) -> usize {
        self as usize
    }
    const fn shift(self) -> u32 {
        8 * self as u32
    }
    /// The outputs that exist: 8 standard, 8 configurable, 2 tool (the mask's other bits are
    /// reserved).
    const fn width(self) -> u8 {
        match self {
            DigitalGroup::Tool => 0b11,
            _ => 0xff,
        }
    }
}

/// Analog output domains (`standard_analog_output_type`, `analog_io_types`): 0 current, 1 voltage.
const VOLTAGE_RANGE: f64 = 10.0; // 0-10 V
const CURRENT_RANGE: (f64, f64) = (0.004, 0.020); // 4-20 mA

#[derive(Clone, Debug)]
pub struct Io {
    digital_mask: [u8; 3],
    digital_value: [u8; 3],
    analog_mask: u8,
    analog_type: u8,
    analog_ratio: [f64; 2],
    slider_mask: u32,
    slider_fraction: f64,
    /// `external_force_torque` as last written [N, N m] (read by `ft_rtde_input_enable`; no
    /// program here uses it).
    pub external_force_torque: [f64; 6],
    /// Digital groups, analog outputs, slider: written in the package being applied.
    touched: [bool; 3],
    touched_analog: bool,
    touched_slider: bool,
    /// `actual_digital_output_bits`.
    pub digital_output_bits: u64,
    /// Bit k: analog output k is in the voltage domain.
    analog_output_voltage: u8,
    analog_output_ratio: [f64; 2],
    /// The speed slider, [0, 1] (`target_speed_fraction`).
    pub speed_slider: f64,
}

impl Default for Io {
    /// A controller at boot: every output off, the slider at 100 %, both analog outputs at 0 in
    /// the voltage domain (0 V; a current output reads at least 4 mA).
    fn default() -> Self {
        Self {
            digital_mask: [0; 3],
            digital_value: [0; 3],
            analog_mask: 0,
            analog_type: 0,
            analog_ratio: [0.0; 2],
            slider_mask: 0,
            slider_fraction: 0.0,
            external_force_torque: [0.0; 6],
            touched: [false; 3],
            touched_analog: false,
            touched_slider: false,
            digital_output_bits: 0,
            analog_output_voltage: 0b11,
            analog_output_ratio: [0.0; 2],
            speed_slider: 1.0,
        }
    }
}

impl Io {
    /// Latches one field of a data package; a value of another type than the field's is ignored
    /// (the session checks types against the recipe).
    pub fn write(&mut self, field: IoField, v: Value) {
        match (field, v) {
            (IoField::SpeedSliderMask, Value::Uint32(m)) => {
                self.slider_mask = m;
                self.touched_slider = true;
            }
            (IoField::SpeedSliderFraction, Value::Double(f)) => {
                self.slider_fraction = f;
                self.touched_slider = true;
            }
            (IoField::DigitalOutputMask(g), Value::Uint8(m)) => {
                self.digital_mask[g.index()] = m;
                self.touched[g.index()] = true;
            }
            (IoField::DigitalOutput(g), Value::Uint8(b)) => {
                self.digital_value[g.index()] = b;
                self.touched[g.index()] = true;
            }
            (IoField::StandardAnalogOutputMask, Value::Uint8(m)) => {
                self.analog_mask = m;
                self.touched_analog = true;
            }
            (IoField::StandardAnalogOutputType, Value::Uint8(t)) => {
                self.analog_type = t;
                self.touched_analog = true;
            }
            (IoField::StandardAnalogOutput(k), Value::Double(r)) if k < 2 => {
                self.analog_ratio[k] = r;
                self.touched_analog = true;
            }
            (IoField::ExternalForceTorque, Value::Vector6d(w)) => self.external_force_torque = w,
            _ => {}
        }
    }

    /// Applies the package just written: the masked digital outputs take their values, the
    /// masked analog outputs their domain and ratio, and the slider its fraction when
    /// `speed_slider_mask` bit 0 is set (0 = leave the slider). A ratio or fraction that is not
    /// finite leaves its output as it was; finite ones are clamped to [0, 1].
    pub fn apply(&mut self) {
        for g in DigitalGroup::ALL {
            if std::mem::take(&mut self.touched[g.index()]) {
                let m = u64::from(self.digital_mask[g.index()] & g.width()) << g.shift();
                let v = u64::from(self.digital_value[g.index()]) << g.shift();
                self.digital_output_bits = (self.digital_output_bits & !m) | (v & m);
            }
        }
        if std::mem::take(&mut self.touched_analog) {
            for k in 0..2 {
                let bit = 1u8 << k;
                if self.analog_mask & bit == 0 || !self.analog_ratio[k].is_finite() {
                    continue;
                }
                self.analog_output_voltage = (self.analog_output_voltage & !bit) | (self.analog_type & bit);
                self.analog_output_ratio[k] = self.analog_ratio[k].clamp(0.0, 1.0);
            }
        }
        if std::mem::take(&mut self.touched_slider) && self.slider_mask & 1 == 1 && self.slider_fraction.is_finite() {
            self.speed_slider = self.slider_fraction.clamp(0.0, 1.0);
        }
    }

    /// `standard_analog_output0` / `1` [V or A]: the ratio of 0-10 V or of 4-20 mA.
    pub fn standard_analog_output(&self, k: usize) -> f64 {
        let r = self.analog_output_ratio[k.min(1)];
        if self.analog_output_voltage >> k.min(1) & 1 == 1 {
            VOLTAGE_RANGE * r
        } else {
            CURRENT_RANGE.0 + (CURRENT_RANGE.1 - CURRENT_RANGE.0) * r
        }
    }

    /// `analog_io_types`: bits 0-1 the analog inputs, 2-3 the outputs (1 = voltage). The inputs
    /// are not modelled and read as voltage inputs at 0 V.
    pub fn analog_io_types(&self) -> u32 {
        0b11 | u32::from(self.analog_output_voltage) << 2
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn package(io: &mut Io, fields: &[(&str, Value)]) {
        for (n, v) in fields {
            io.write(IoField::parse(n).expect(n), *v);
        }
        io.apply();
    }

    /// Only the masked bits change, in each group's own byte; reserved tool bits stay off.
    #[test]
    fn masks_select_the_outputs_a_package_changes() {
        let mut io = Io::default();
        package(
            &mut io,
            &[("standard_digital_output", Value::Uint8(0xff)), ("standard_digital_output_mask", Value::Uint8(0x0f))],
        );
        assert_eq!(io.digital_output_bits, 0x0f);
        package(
            &mut io,
            &[("standard_digital_output_mask", Value::Uint8(0x03)), ("standard_digital_output", Value::Uint8(0x00))],
        );
        assert_eq!(io.digital_output_bits, 0x0c);
        package(
            &mut io,
            &[("tool_digital_output_mask", Value::Uint8(0xff)), ("tool_digital_output", Value::Uint8(0xff))],
        );
        package(
            &mut io,
            &[
                ("configurable_digital_output_mask", Value::Uint8(0x81)),
                ("configurable_digital_output", Value::Uint8(0x80)),
            ],
        );
        assert_eq!(io.digital_output_bits, 0b11 << 16 | 0x80 << 8 | 0x0c);
        // A value alone uses the mask latched before it.
        package(&mut io, &[("configurable_digital_output", Value::Uint8(0x01))]);
        assert_eq!(io.digital_output_bits >> 8 & 0xff, 0x01);
    }

    /// Mask 0 leaves the slider where the last mask-1 package put it; NaN changes nothing.
    #[test]
    fn the_slider_moves_only_with_mask_bit_0() {
        let mut io = Io::default();
        assert_eq!(io.speed_slider, 1.0);
        package(&mut io, &[("speed_slider_mask", Value::Uint32(1)), ("speed_slider_fraction", Value::Double(0.3))]);
        assert_eq!(io.speed_slider, 0.3);
        package(&mut io, &[("speed_slider_mask", Value::Uint32(0)), ("speed_slider_fraction", Value::Double(0.9))]);
        assert_eq!(io.speed_slider, 0.3);
        package(
            &mut io,
            &[("speed_slider_mask", Value::Uint32(1)), ("speed_slider_fraction", Value::Double(f64::NAN))],
        );
        assert_eq!(io.speed_slider, 0.3);
        package(&mut io, &[("speed_slider_fraction", Value::Double(7.0))]);
        assert_eq!(io.speed_slider, 1.0);
    }

    #[test]
    fn analog_outputs_take_domain_and_ratio_of_their_mask_bit() {
        let mut io = Io::default();
        assert_eq!((io.standard_analog_output(0), io.analog_io_types()), (0.0, 0b1111));
        package(
            &mut io,
            &[
                ("standard_analog_output_mask", Value::Uint8(0b10)),
                ("standard_analog_output_type", Value::Uint8(0b00)),
                ("standard_analog_output_0", Value::Double(0.7)),
                ("standard_analog_output_1", Value::Double(0.5)),
            ],
        );
        // Output 1 only: 4 mA + 0.5 * 16 mA; output 0 keeps 0 V.
        assert_eq!(io.standard_analog_output(0), 0.0);
        assert!((io.standard_analog_output(1) - 0.012).abs() < 1e-12);
        assert_eq!(io.analog_io_types(), 0b0111);
        package(
            &mut io,
            &[("standard_analog_output_mask", Value::Uint8(0b01)), ("standard_analog_output_type", Value::Uint8(0b01))],
        );
        assert_eq!(io.standard_analog_output(0), 7.0);
    }
}
